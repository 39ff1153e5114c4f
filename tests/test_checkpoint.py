"""Checkpoints hold tensors and plain data: round trips, the class allowlist, files that would
run code when unpickled, the upgrade of old files, and the `pretrained` alias."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

import bwm.checkpoint as ckpt
from bwm.checkpoint import decode, encode, load_checkpoint, resolve_checkpoint, save_checkpoint
from bwm.cli import main
from bwm.controller import ControllerState, Mixture
from bwm.errors import BwmInputError
from bwm.filter import FilterCfg
from bwm.model import ModelCfg
from bwm.model.transformer import KVCache
from bwm.train.config import PPOCfg, TrainCfg


class _Marker:
    """Unpickling this creates the marker file (what a malicious checkpoint would do)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


@pytest.fixture
def marker(tmp_path) -> Path:
    return tmp_path / "MARKER"


def test_nested_configs_round_trip_exactly(tmp_path):
    cfg = TrainCfg(
        policy="mlp",
        corpus=Path("data/corpus/manifest.json"),
        ppo=PPOCfg(desired_kl=None, lr_bounds=(1e-6, 1e-2)),
        model=dataclasses.replace(ModelCfg(), num_layers=2),
        mlp_hidden=(8, 4),
    )
    t = torch.arange(6.0).reshape(2, 3)
    payload = {
        "train_cfg": cfg,
        "filter": FilterCfg(r_safe=math.inf),
        "policy": {"w": t},
        "history": [{"loss": 0.5, "kl": float("inf")}],
        "sim": {"state": np.arange(4, dtype=np.float64), 3: None},
        "counter": np.int64(7),
    }
    save_checkpoint(tmp_path / "c.pt", payload)
    back = load_checkpoint(tmp_path / "c.pt")
    assert back["train_cfg"] == cfg and isinstance(back["train_cfg"].corpus, Path)
    assert back["filter"].r_safe == math.inf
    assert torch.equal(back["policy"]["w"], t)
    assert back["history"] == payload["history"]
    np.testing.assert_array_equal(back["sim"]["state"], np.arange(4.0))
    assert back["sim"][3] is None and back["counter"] == 7 and type(back["counter"]) is int


def test_named_tuples_and_tensor_dataclasses_round_trip():
    b = 2
    cache = KVCache(
        k=torch.zeros(b, 1, 3, 1, 2),
        v=torch.ones(b, 1, 3, 1, 2),
        valid=torch.zeros(b, 3, dtype=torch.bool),
        pos=torch.arange(b),
        t=torch.tensor(5),
    )
    mix = Mixture(torch.rand(b, 4), torch.rand(b, 4, 3), torch.rand(b, 4, 3))
    state = ControllerState(cache, mix, torch.tensor([True, False]), torch.zeros(b, 29))
    back = decode(encode(state))
    assert type(back) is ControllerState and type(back.mixture) is Mixture
    assert type(back.cache) is KVCache and torch.equal(back.cache.v, cache.v)
    assert torch.equal(back.mixture.mu, mix.mu) and torch.equal(back.has_mixture, state[2])


def test_objects_outside_the_codec_are_refused_when_saving(tmp_path):
    with pytest.raises(TypeError, match="set"):
        save_checkpoint(tmp_path / "c.pt", {"x": {1, 2}})
    assert not (tmp_path / "c.pt").exists()  # nothing half-written


@pytest.mark.parametrize(
    "name",
    [
        "os:system",  # not bwm
        "bwm.checkpoint:torch",  # a module, not a class
        "bwm.errors:BwmInputError",  # a class, but neither dataclass nor named tuple
        "bwm.train.config:NoSuchCfg",
        "bwmx.evil:Cfg",  # a prefix of "bwm." is not enough
    ],
)
def test_tagged_classes_outside_the_allowlist_are_refused(tmp_path, name):
    raw = {
        ckpt.FORMAT_KEY: ckpt.FORMAT_VERSION,
        "policy": {},
        "train_cfg": {ckpt.TAG: "dataclass", "class": name, "fields": {}},
    }
    torch.save(raw, tmp_path / "c.pt")
    with pytest.raises(BwmInputError, match="does not read"):
        load_checkpoint(tmp_path / "c.pt")


def test_unknown_fields_are_refused_and_missing_ones_take_defaults(tmp_path):
    enc = encode({"policy": {}, "train_cfg": PPOCfg(), ckpt.FORMAT_KEY: ckpt.FORMAT_VERSION})
    del enc["train_cfg"]["fields"]["gamma"]
    torch.save(enc, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt")["train_cfg"].gamma == PPOCfg().gamma
    enc["train_cfg"]["fields"]["warp_drive"] = 1
    torch.save(enc, tmp_path / "new.pt")
    with pytest.raises(BwmInputError, match="warp_drive"):
        load_checkpoint(tmp_path / "new.pt")


def test_a_checkpoint_that_would_run_code_is_refused_without_running_it(tmp_path, marker):
    path = tmp_path / "evil.pt"
    torch.save({"policy": {}, "train_cfg": _Marker(marker), "iteration": 1}, path)
    with pytest.raises(BwmInputError, match="bwm checkpoint upgrade"):
        load_checkpoint(path)
    assert not marker.exists()


@pytest.fixture
def split_dir(tmp_path, g1, g1_model):
    from tests.conftest import standing_motion

    from bwm.eval.splits import build_splits
    from bwm.motion.corpus import ClipEntry, Corpus
    from bwm.motion.io import write_npz

    root = tmp_path / "corpus"
    root.mkdir()
    clips = []
    for i in range(2):
        m = dataclasses.replace(standing_motion(g1, num_frames=30), name=f"c{i}")
        write_npz(root / f"c{i}.npz", m, g1_model)
        clips.append(ClipEntry(name=m.name, motion=f"c{i}.npz", num_frames=30, duration_s=0.58))
    build_splits(Corpus(root=root, robot="g1", clips=tuple(clips)), tmp_path / "splits")
    return tmp_path / "splits"


def test_every_command_refuses_the_marker_files(tmp_path, marker, capsys, split_dir):
    """`bwm motion info`, `export`, `play` and `eval`: one line each, and nothing runs."""
    evil_pt, evil_pkl = tmp_path / "evil.pt", tmp_path / "evil.pkl"
    torch.save({"policy": {}, "train_cfg": _Marker(marker), "iteration": 1}, evil_pt)
    with open(evil_pkl, "wb") as f:
        pickle.dump({"fps": 30.0, "root_pos": _Marker(marker), "dof_pos": None}, f)
    capsys.readouterr()
    assert main(["motion", "info", str(evil_pkl)]) != 0
    assert "refused to load posix.system" in capsys.readouterr().out
    commands = [
        ["export", str(evil_pt), "--onnx", str(tmp_path / "x.onnx")],
        ["play", str(evil_pt), "--motion", str(tmp_path / "none.npz"), "--duration-s", "0.1"],
        ["eval", str(evil_pt), "--split-dir", str(split_dir), "--workers", "1"],
    ]
    for argv in commands:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "pickled Python objects" in err, (argv, err)
    assert not marker.exists()
    assert not (tmp_path / "x.onnx").exists()


def test_upgrade_converts_an_old_checkpoint(tmp_path, capsys):
    old, new = tmp_path / "old.pt", tmp_path / "new.pt"
    cfg = TrainCfg(num_envs=4, iterations=3)
    torch.save({"policy": {"w": torch.ones(2)}, "train_cfg": cfg}, old)  # the old format
    with pytest.raises(BwmInputError, match="upgrade"):
        load_checkpoint(old)
    assert main(["checkpoint", "upgrade", str(old), str(new)]) == 0
    assert "only convert checkpoints you trust" in capsys.readouterr().err
    back = load_checkpoint(new)
    assert back["train_cfg"] == cfg and torch.equal(back["policy"]["w"], torch.ones(2))


def test_upgrade_fills_fields_an_older_config_lacked(tmp_path):
    # A config pickled by an older bwm unpickles without the fields added since.
    old, new = tmp_path / "old.pt", tmp_path / "new.pt"
    cfg = TrainCfg(num_envs=4, iterations=3)
    stale = copy.copy(cfg)
    object.__delattr__(stale, "env")
    torch.save({"policy": {"w": torch.ones(2)}, "train_cfg": stale}, old)
    assert main(["checkpoint", "upgrade", str(old), str(new)]) == 0
    back = load_checkpoint(new)["train_cfg"]
    assert back.num_envs == 4 and back.env == TrainCfg().env


def test_damaged_checkpoints_give_one_clear_error(tmp_path):
    good = tmp_path / "good.pt"
    save_checkpoint(good, {"policy": {"w": torch.ones(100)}, "train_cfg": PPOCfg()})
    data = good.read_bytes()
    cases = {"empty": b"", "truncated": data[: len(data) // 2], "text": b"hello"}
    for name, blob in cases.items():
        (tmp_path / f"{name}.pt").write_bytes(blob)
        with pytest.raises(BwmInputError, match="not a"):
            load_checkpoint(tmp_path / f"{name}.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(BwmInputError, match="not a bwm checkpoint"):
        load_checkpoint(tmp_path / "list.pt")


def test_pretrained_names_the_single_shipped_checkpoint(tmp_path, monkeypatch):
    shipped = tmp_path / "bwm"
    monkeypatch.setattr(ckpt.importlib.resources, "files", lambda _pkg: shipped)
    with pytest.raises(BwmInputError, match="0 pretrained checkpoints"):
        resolve_checkpoint("pretrained")
    (shipped / "pretrained").mkdir(parents=True)
    (shipped / "pretrained" / "bwm_g1.pt").write_bytes(b"")
    (shipped / "pretrained" / "README.md").write_text("")
    assert resolve_checkpoint("pretrained") == shipped / "pretrained" / "bwm_g1.pt"
    assert resolve_checkpoint(Path("runs/x.pt")) == Path("runs/x.pt")


def test_a_trained_checkpoint_runs_in_export_play_and_eval(tmp_path, g1, g1_model, monkeypatch):
    import io
    import sys

    from tests.conftest import standing_motion
    from tests.train.test_runner import _cfg, _runner

    from bwm.eval.policy import load_eval_policy
    from bwm.motion.io import write_npz

    runner = _runner(_cfg(tmp_path, "bwm", iterations=1, save_interval=1))
    runner.learn()
    latest = tmp_path / "run" / "latest.pt"
    write_npz(tmp_path / "clip.npz", standing_motion(g1, num_frames=20), g1_model)
    onnx = tmp_path / "step.onnx"
    assert main(["export", str(latest), "--onnx", str(onnx)]) == 0 and onnx.is_file()
    play = ["play", str(latest), "--motion", str(tmp_path / "clip.npz"), "--duration-s", "0.1"]
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))  # the console reads R_safe from stdin
    assert main(play) == 0
    policy = load_eval_policy(latest, num_envs=2)
    ours = runner.policy.model.state_dict()
    assert all(torch.equal(ours[k], v) for k, v in policy.module.state_dict().items())
    assert "BWM" in policy.name and policy.controller is not None


def _bwm_checkpoint(path, model_cfg, weights):
    save_checkpoint(path, {"policy": weights, "train_cfg": TrainCfg(model=model_cfg)})


def test_weights_that_do_not_fit_their_config_are_refused(tmp_path):
    from tests.small_model import SMALL

    from bwm.checkpoint import load_network
    from bwm.model import BehaviorWorldModel

    weights = {f"model.{k}": v for k, v in BehaviorWorldModel(SMALL).state_dict().items()}
    _bwm_checkpoint(tmp_path / "ok.pt", SMALL, weights)
    cfg, module = load_network(tmp_path / "ok.pt")
    assert isinstance(module, BehaviorWorldModel) and cfg.model == SMALL
    # A config naming a network of ~10^13 parameters: refused without building it.
    huge = dataclasses.replace(SMALL, d_model=1 << 20, ffn_dim=1 << 22)
    _bwm_checkpoint(tmp_path / "huge.pt", huge, weights)
    with pytest.raises(BwmInputError, match="do not fit its config"):
        load_network(tmp_path / "huge.pt")
    key = next(iter(weights))
    _bwm_checkpoint(tmp_path / "shape.pt", SMALL, {**weights, key: torch.zeros(3)})
    with pytest.raises(BwmInputError, match=f"first difference: {key[len('model.') :]}"):
        load_network(tmp_path / "shape.pt")
    _bwm_checkpoint(tmp_path / "text.pt", SMALL, {**weights, key: "not a tensor"})
    with pytest.raises(BwmInputError, match="not all named tensors"):
        load_network(tmp_path / "text.pt")


def test_upgrade_refuses_an_old_checkpoint_that_would_run_code(tmp_path, marker, capsys):
    # `bwm checkpoint upgrade` reads pickles, but only plain data: a file naming a callable
    # (here os.system through __reduce__) is refused before anything in it is read.
    evil = tmp_path / "evil.pt"
    torch.save({"policy": {"w": torch.ones(2)}, "train_cfg": _Marker(marker)}, evil)
    assert main(["checkpoint", "upgrade", str(evil), str(tmp_path / "new.pt")]) == 2
    assert "no bwm checkpoint holds" in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "new.pt").exists()
