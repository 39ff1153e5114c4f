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
