"""The `bwm` command line, called in-process."""

from __future__ import annotations

import numpy as np
from tests.conftest import standing_motion

from bwm.cli import COMMANDS, main
from bwm.motion.io import read_motion, write_npz


def test_usage_lists_every_command(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert all(f"bwm {name}" in out for name in COMMANDS)
    assert main(["nonsense"]) == 2


def test_motion_info_and_convert(g1, g1_model, tmp_path, capsys):
    write_npz(tmp_path / "a.npz", standing_motion(g1), g1_model)
    assert main(["motion", "info", str(tmp_path / "a.npz")]) == 0
    assert "| a " in capsys.readouterr().out
    assert main(["motion", "convert", str(tmp_path / "a.npz"), str(tmp_path / "a.pkl")]) == 0
    back = read_motion(tmp_path / "a.pkl", g1.joint_names, fps=None)
    np.testing.assert_allclose(back.joint_pos, standing_motion(g1).joint_pos)


def test_bad_file_gives_one_clear_error(tmp_path, capsys):
    (tmp_path / "x.bvh").write_text("")
    assert main(["motion", "convert", str(tmp_path / "x.bvh"), str(tmp_path / "y.npz")]) == 2
    err = capsys.readouterr().err
    assert "x.bvh" in err and "Fix:" in err and "Traceback" not in err


def test_import_skips_a_bad_clip_and_keeps_the_rest(g1, g1_model, tmp_path, capsys):
    write_npz(tmp_path / "good.npz", standing_motion(g1), g1_model)
    np.savez(tmp_path / "broken.npz", joint_pos=np.zeros((3, 36)))
    out = tmp_path / "corpus"
    files = [str(tmp_path / "broken.npz"), str(tmp_path / "good.npz")]
    assert main(["motion", "import", *files, "--out", str(out)]) == 1
    assert "1 of 2 imported" in capsys.readouterr().out
    assert (out / "good.npz").is_file() and (out / "manifest.json").is_file()


def test_augment_adds_mirrors_and_speeds_and_skips_a_bad_clip(g1, g1_model, tmp_path, capsys):
    from bwm.motion.augment import mirror
    from bwm.motion.corpus import load_corpus

    src = tmp_path / "src"
    write_npz(src / "turn.npz", standing_motion(g1, num_frames=61), g1_model)
    write_npz(src / "walk.npz", standing_motion(g1, num_frames=61), g1_model)
    np.savez(src / "broken.npz", joint_pos=np.zeros((3, 36)))
    assert (
        main(["motion", "import", str(src / "turn.npz"), str(src / "walk.npz"), "--out", str(src)])
        == 0
    )
    (src / "turn.npz").replace(src / "keep.npz")
    (src / "broken.npz").replace(src / "turn.npz")  # the manifest's turn clip is now unreadable
    write_npz(src / "turn2.npz", standing_motion(g1, num_frames=61), g1_model)
    assert main(["motion", "import", str(src / "turn2.npz"), "--out", str(src)]) == 0
    out = tmp_path / "aug"
    argv = ["motion", "augment", str(src / "manifest.json"), "--out", str(out)]
    assert main([*argv, "--speeds", "2", "--speed-match", "turn"]) == 1
    assert "skipped" in capsys.readouterr().out
    corpus = load_corpus(out / "manifest.json")
    names = [c.name for c in corpus.clips]
    assert names == ["turn", "walk", "turn2", "walk__mirror", "turn2__mirror", "turn2__x2",
                     "turn2__x2__mirror"]  # fmt: skip
    fast = corpus.clips[names.index("turn2__x2")]
    assert fast.num_frames == 31 and abs(fast.duration_s - 0.6) < 1e-9
    mirrored = read_motion(corpus.path(corpus.clips[3].motion), g1.joint_names)
    expected = mirror(read_motion(src / "walk.npz", g1.joint_names))
    np.testing.assert_allclose(mirrored.joint_pos, expected.joint_pos, atol=1e-6)
