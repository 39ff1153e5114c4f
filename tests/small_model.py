"""The small network the model, export and training tests share (timing needs no skill)."""

from bwm.model import ModelCfg

SMALL = ModelCfg(
    d_model=32,
    num_layers=2,
    num_heads=2,
    attn_window=8,
    ffn_dim=64,
    encoder_hidden=(64,),
    decoder_hidden=(64,),
)
"""Two layers of width 32 with an 8-frame window; the paper's interfaces."""
