"""Finite scalar quantization, after Mentzer et al. 2023 (arXiv 2309.15505, App. A.1).

"Finite Scalar Quantization: VQ-VAE Made Simple", ICLR 2024. Written by hand rather than taken
from a dependency: it is ten lines. The bound follows the paper's reference code as also found in
lucidrains/vector-quantize-pytorch (finite_scalar_quantization.py, v1.31.0, commit 0d7d1aa). For
L = 32 levels the bounded value lies in (-16.0155, 15.0155) and rounds to the 32 integers -16..15;
normalised by L // 2 = 16 the codes are {-1, -15/16, ..., 15/16} and zero maps exactly to zero.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

FSQ_EPS = 1e-3
"""Keeps tanh's open range from losing the extreme level (Mentzer et al. App. A.1)."""


def round_ste(x: Tensor) -> Tensor:
    """Round to the nearest integer with a straight-through (identity) gradient.

    Args:
        x: Any shape.

    Returns:
        round(x) in the forward pass; d/dx is the identity in the backward pass. Same shape.
    """
    return x + (torch.round(x) - x).detach()


def fsq_bound(z: Tensor, levels: int) -> Tensor:
    """Squash each scalar into the open interval that rounds to exactly `levels` integers.

    Args:
        z: Unbounded latent, any shape.
        levels: Levels L per dimension, >= 2.

    Returns:
        tanh(z + shift) * half_l - offset. Same shape as z.
    """
    half_l = (levels - 1) * (1.0 + FSQ_EPS) / 2.0
    # Even L has no integer at the centre of its range: the offset moves the range to -L/2..L/2-1
    # and the shift makes z = 0 land on the integer 0.
    offset = 0.5 if levels % 2 == 0 else 0.0
    shift = math.atanh(offset / half_l)
    return torch.tanh(z + shift) * half_l - offset


def fsq(z: Tensor, levels: int) -> Tensor:
    """Quantize each scalar of z to one of `levels` codes in [-1, 1], straight-through.

    Args:
        z: Unbounded latent, any shape (typically (..., latent_dim)).
        levels: Levels L per dimension, >= 2.

    Returns:
        round(bound(z)) / (L // 2), with the gradient of bound(z) / (L // 2). Same shape as z.
    """
    return round_ste(fsq_bound(z, levels)) / (levels // 2)
