"""The procedural-clip cache is .npz data: bit-exact round trips, damaged entries regenerated."""

from __future__ import annotations

import numpy as np

from bwm.synth.clip import SYNTH_VERSION, make_clip


def _same(a, b) -> None:
    for k in ("root_pos_w", "root_quat_w", "joint_pos"):
        np.testing.assert_array_equal(getattr(a.motion, k), getattr(b.motion, k))
    for x, y in zip(a.terrain.arrays(), b.terrain.arrays(), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.stance, b.stance)
    assert (a.kind, a.seed, a.label, a.meta, a.contact_links) == (
        b.kind,
        b.seed,
        b.label,
        b.meta,
        b.contact_links,
    )
    assert (a.motion.fps, a.motion.meta, a.terrain.params) == (
        b.motion.fps,
        b.motion.meta,
        b.terrain.params,
    )


def test_cached_clip_is_the_generated_one_and_damage_regenerates(tmp_path, monkeypatch):
    monkeypatch.setenv("BWM_CACHE", str(tmp_path))
    fresh = make_clip("step", 11, use_cache=False)
    first = make_clip("step", 11)
    entry = tmp_path / "synth" / f"v{SYNTH_VERSION}" / "step_11.npz"
    assert entry.is_file() and not list(entry.parent.glob("*.pkl"))
    _same(fresh, make_clip("step", 11))
    _same(fresh, first)
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    _same(fresh, make_clip("step", 11))
    assert entry.stat().st_size > 100  # rewritten whole
