"""Every checkpoint records the clips it trained on; training defaults to the training split."""

from __future__ import annotations

import dataclasses

from tests.conftest import standing_motion
from tests.small_model import SMALL
from tests.train.toy_env import ToyEnv

from bwm.eval.leak import checkpoint_record
from bwm.eval.splits import SplitCfg, held_out_groups
from bwm.motion.corpus import ClipEntry, Corpus
from bwm.motion.fingerprint import training_record
from bwm.motion.io import write_npz
from bwm.train.config import PPOCfg, TrainCfg
from bwm.train.run import _corpus, build_runner


def _small_corpus(root, g1, g1_model, count=12) -> Corpus:
    root.mkdir(parents=True)
    clips = []
    for i in range(count):
        m = dataclasses.replace(standing_motion(g1, num_frames=40, wiggle_rad=0.1 + 0.01 * i))
        write_npz(root / f"c{i}.npz", m, g1_model)
        clips.append(
            ClipEntry(name=f"c{i}", motion=f"c{i}.npz", num_frames=40, duration_s=0.78,
                      group="pair" if i < 2 else "")
        )  # fmt: skip
    return Corpus(root=root, robot="g1", clips=tuple(clips))


def test_a_checkpoint_stores_the_record_of_its_corpus(tmp_path, g1, g1_model):
    corpus = _small_corpus(tmp_path / "corpus", g1, g1_model, 3)
    cfg = TrainCfg(
        num_envs=4, iterations=1, out_dir=tmp_path / "run", model=SMALL,
        ppo=PPOCfg(num_steps_per_env=4, num_epochs=1, num_minibatches=1),
    )  # fmt: skip
    runner = build_runner(cfg, env=ToyEnv(cfg.num_envs, seed=0), corpus=corpus)
    path = runner.save(tmp_path / "run" / "model.pt")
    assert checkpoint_record(path) == training_record(corpus)
    assert [c["group"] for c in checkpoint_record(path)["clips"]] == ["pair", "pair", "c2"]


def test_training_without_a_corpus_uses_the_cached_training_split(
    tmp_path, g1, g1_model, monkeypatch
):
    corpus = _small_corpus(tmp_path / "samples_src", g1, g1_model)

    def fake_fetch(root=None):
        return corpus

    monkeypatch.setattr("bwm.motion.samples.fetch_samples", fake_fetch)
    monkeypatch.setenv("BWM_CACHE", str(tmp_path / "cache"))
    cfg = TrainCfg(num_envs=4, iterations=1, out_dir=tmp_path / "run", model=SMALL)
    train = _corpus(cfg)
    held, _ = held_out_groups(list(corpus.clips), SplitCfg(seed=0))
    assert held  # the draw holds something out of this corpus
    expected = [c.name for c in corpus.clips if c.group_key not in held]
    assert [c.name for c in train.clips] == expected
    meta = tmp_path / "cache" / "samples" / "splits" / "splits.json"
    built = meta.stat().st_mtime_ns
    assert [c.name for c in _corpus(cfg).clips] == expected
    assert meta.stat().st_mtime_ns == built  # built once, then read
    samples = tmp_path / "cache" / "samples"
    assert sorted(p.name for p in samples.iterdir()) == ["splits"]  # no temporary folder left
    # Other samples (the corpus grew): the split is rebuilt from them.
    corpus = dataclasses.replace(corpus, clips=corpus.clips[:-1])
    assert [c.name for c in _corpus(cfg).clips] == [n for n in expected if n != "c11"]


def test_a_shipped_student_keeps_the_record(tmp_path, g1, g1_model):
    from bwm.train.distill_run import ship_checkpoint

    corpus = _small_corpus(tmp_path / "corpus", g1, g1_model, 2)
    cfg = TrainCfg(num_envs=4, iterations=1, out_dir=tmp_path / "run", model=SMALL)
    runner = build_runner(cfg, env=ToyEnv(cfg.num_envs, seed=0), corpus=corpus)
    path = runner.save(tmp_path / "run" / "model.pt")
    shipped = ship_checkpoint(path, tmp_path / "shipped.pt", half=True)
    assert checkpoint_record(shipped) == training_record(corpus)
