"""Fuzzing the motion readers: every corrupted file is read correctly or refused with
`BwmInputError`, never another exception, never a hang.

The default run fuzzes seed clips the test writes itself (every format); the slow run adds
more cases and, where `bwm data samples` has run, seeds made from the real sample clips.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.fuzz.mutate import FORMATS, Seed, make_case, seed_from_bytes

from bwm.errors import BwmInputError
from bwm.motion.io import read_motion, write_motion
from bwm.motion.motion import UNIT_QUAT_TOLERANCE, Motion
from bwm.motion.samples import samples_manifest

FAST_CASES = 64
"""Cases per seed layout in the default run (4 layouts: 256)."""
SLOW_CASES = 300
"""Further cases per seed layout and seed clip in the slow run (4 layouts: >= 1,200)."""
CASE_TIMEOUT_S = 30
"""A case that takes longer is a hang (one read takes milliseconds)."""


def _qpos_npz(motion: Motion) -> bytes:
    """The holosoma / BeyondMimic variant: 7 root values, then the joints, in `joint_pos`."""
    qpos = np.concatenate([motion.root_pos_w, motion.root_quat_w, motion.joint_pos], 1)
    buf = io.BytesIO()
    np.savez(
        buf, fps=np.array([motion.fps]), joint_pos=qpos, joint_names=np.array(motion.joint_names)
    )
    return buf.getvalue()


def _seeds(motion: Motion, rm, folder) -> dict[str, Seed]:
    """`motion` written in every layout by bwm's own writers."""
    out = {}
    for fmt in FORMATS:
        if fmt == "npz-qpos":
            data = _qpos_npz(motion)
        else:
            path = folder / f"{motion.name}.{fmt}"
            write_motion(path, motion, rm)
            data = path.read_bytes()
        out[fmt] = seed_from_bytes(fmt, data)
    return out


@pytest.fixture(scope="module")
def seeds(tmp_path_factory, g1, g1_model) -> dict[str, Seed]:
    clip = standing_motion(g1, num_frames=60, fps=30.0)  # 30 Hz: reading resamples
    return _seeds(clip, g1_model, tmp_path_factory.mktemp("seeds"))


def _sample_seeds(tmp_path_factory, g1, g1_model) -> list[dict[str, Seed]]:
    """Seeds from two real sample clips (their first 4 s), if they were fetched already."""
    manifest = samples_manifest()
    if not manifest.is_file():
        return []
    from bwm.motion.corpus import load_corpus

    corpus = load_corpus(manifest)
    folder = tmp_path_factory.mktemp("sample_seeds")
    out = []
    for clip in corpus.clips[:2]:
        motion = read_motion(corpus.path(clip.motion), g1.joint_names, fps=None)
        out.append(_seeds(motion.slice(0, min(200, motion.num_frames)), g1_model, folder))
    return out


def _check(case, seed: Seed, path, joint_names) -> None:
    """The reader's verdict on one case against what the case expects."""
    path.write_bytes(case.data)
    try:
        motion = read_motion(path, joint_names, fps=50.0, csv_fps=30.0)
    except BwmInputError as exc:
        assert case.expect != "same", f"{case.name}: refused a valid file ({exc})"
        assert str(path) in str(exc) and "Fix:" in str(exc), case.name
        return
    assert case.expect != "refuse", f"{case.name}: accepted a file that must be refused"
    # Accepted: it must be a usable clip.
    t = motion.num_frames
    assert t >= 2 and motion.fps == 50.0, case.name
    assert motion.joint_pos.shape == (t, len(joint_names)), case.name
    for arr in (motion.root_pos_w, motion.root_quat_w, motion.joint_pos):
        assert arr.dtype == np.float64 and np.isfinite(arr).all(), case.name
    norms = np.linalg.norm(motion.root_quat_w, axis=1)
    assert np.abs(norms - 1).max() < UNIT_QUAT_TOLERANCE, case.name
    if case.expect == "same":
        seed_path = path.with_name("seed" + case.suffix)
        seed_path.write_bytes(seed.data)
        ref = read_motion(seed_path, joint_names, fps=50.0, csv_fps=30.0)
        np.testing.assert_array_equal(motion.joint_pos, ref.joint_pos, err_msg=case.name)


@pytest.mark.timeout(CASE_TIMEOUT_S)
@pytest.mark.parametrize("index", range(FAST_CASES))
@pytest.mark.parametrize("fmt", FORMATS)
def test_corrupted_file_is_read_or_refused(seeds, fmt, index, tmp_path, g1):
    case = make_case(seeds[fmt], index)
    _check(case, seeds[fmt], tmp_path / f"case{case.suffix}", g1.joint_names)


@pytest.mark.slow
@pytest.mark.timeout(CASE_TIMEOUT_S)
@pytest.mark.parametrize("index", range(FAST_CASES, FAST_CASES + SLOW_CASES))
@pytest.mark.parametrize("fmt", FORMATS)
def test_many_corrupted_files_are_read_or_refused(
    seeds, fmt, index, tmp_path, tmp_path_factory, g1, g1_model, request
):
    if not hasattr(request.config, "_bwm_sample_seeds"):
        request.config._bwm_sample_seeds = _sample_seeds(tmp_path_factory, g1, g1_model)
    for k, seed_set in enumerate([seeds, *request.config._bwm_sample_seeds]):
        case = make_case(seed_set[fmt], index)
        _check(case, seed_set[fmt], tmp_path / f"case{k}{case.suffix}", g1.joint_names)


def test_fuzz_cases_are_deterministic_and_cover_every_mutation(seeds):
    a, b = make_case(seeds["npz"], 7), make_case(seeds["npz"], 7)
    assert a == b
    kinds = {make_case(seeds[f], i).name.split("-")[2] for f in FORMATS for i in range(FAST_CASES)}
    expected = {"bytes", "delete", "dtype", "shape", "extreme", "fps", "names", "quat", "csv"}
    assert expected <= kinds, expected - kinds


def test_names_shuffle_is_a_valid_file(seeds, tmp_path, g1):
    """The oracle's "same" is real: a permuted, correctly named file reads as the seed."""
    for i in range(500):
        case = make_case(seeds["npz"], i)
        if case.name.endswith("names-shuffle"):
            break
    else:
        pytest.fail("no shuffle case in the first 500")
    assert case.data != seeds["npz"].data
    _check(case, seeds["npz"], tmp_path / "shuffled.npz", g1.joint_names)


# ---- named cases -------------------------------------------------------------------------------
@pytest.fixture
def npz_path(tmp_path, g1, g1_model):
    path = tmp_path / "clip.npz"
    write_motion(path, standing_motion(g1), g1_model)
    return path


def _refused(path, g1, match: str) -> BwmInputError:
    with pytest.raises(BwmInputError, match=match) as info:
        read_motion(path, g1.joint_names)
    assert str(path) in str(info.value) and "Fix:" in str(info.value)
    return info.value


def test_corrupt_archive_with_a_bad_crc_is_refused(npz_path, g1):
    data = bytearray(npz_path.read_bytes())
    with np.load(npz_path) as f:
        payload = f["joint_pos"].tobytes()[:64]
    at = data.find(payload) + 10  # inside joint_pos's stored bytes: only the CRC can tell
    data[at] ^= 0xFF
    npz_path.write_bytes(bytes(data))
    _refused(npz_path, g1, "Bad CRC")


@pytest.mark.parametrize("suffix", [".npz", ".pkl", ".csv"])
def test_empty_file_is_refused(tmp_path, g1, suffix):
    (tmp_path / f"empty{suffix}").write_bytes(b"")
    _refused(tmp_path / f"empty{suffix}", g1, "not a|columns")


@pytest.mark.parametrize("suffix", [".npz", ".pkl"])
def test_truncated_file_is_refused(tmp_path, g1, g1_model, suffix):
    path = tmp_path / f"clip{suffix}"
    write_motion(path, standing_motion(g1), g1_model)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    _refused(path, g1, "not a readable")


def test_object_array_is_refused_without_unpickling(npz_path, g1):
    with np.load(npz_path) as f:
        fields = {k: f[k] for k in f.files}
    fields["joint_pos"] = fields["joint_pos"].astype(object)
    np.savez(npz_path, **fields)
    _refused(npz_path, g1, "Object arrays cannot be loaded")


def test_object_array_in_a_pickle_is_refused(tmp_path, g1, g1_model):
    import pickle

    motion = standing_motion(g1)
    raw = {"fps": 50.0, "root_pos": motion.root_pos_w, "root_rot": motion.root_quat_w}
    raw["dof_pos"] = motion.joint_pos.astype(object)
    (tmp_path / "obj.pkl").write_bytes(pickle.dumps(raw))
    _refused(tmp_path / "obj.pkl", g1, "holds Python objects")


@pytest.mark.parametrize("key", ["joint_pos", "fps"])
def test_string_dtype_is_refused(npz_path, g1, key):
    """Numbers stored as text ("0.1") would convert silently: refused, with the field named."""
    with np.load(npz_path) as f:
        fields = {k: f[k] for k in f.files}
    fields[key] = fields[key].astype(str)
    np.savez(npz_path, **fields)
    _refused(npz_path, g1, f"`{key}` holds <U")


def test_string_dtype_in_a_pickle_is_refused(tmp_path, g1, g1_model):
    path = tmp_path / "clip.pkl"
    write_motion(path, standing_motion(g1), g1_model)
    import pickle

    raw = pickle.loads(path.read_bytes())
    path.write_bytes(pickle.dumps({**raw, "dof_pos": raw["dof_pos"].astype(str)}))
    _refused(path, g1, "`dof_pos` holds <U")


@pytest.mark.parametrize(
    ("fps", "match"),
    [(0.0, "fps is 0"), (-50.0, "fps is -50"), (1e9, "fps is 1000000000"), (1e-6, "fps is 1e-06")],
)
def test_bad_frame_rates_are_refused(npz_path, g1, fps, match):
    with np.load(npz_path) as f:
        fields = {k: f[k] for k in f.files}
    np.savez(npz_path, **{**fields, "fps": np.array([fps])})
    _refused(npz_path, g1, match)


def test_cli_reports_a_corrupt_file_in_one_line(npz_path, tmp_path, capsys):
    from bwm.cli import main

    npz_path.write_bytes(npz_path.read_bytes()[:500])
    assert main(["motion", "convert", str(npz_path), str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "Fix:" in err
    assert main(["motion", "info", str(npz_path)]) == 2
    out = capsys.readouterr().out
    assert "unreadable" in out and "Traceback" not in out
    assert not (tmp_path / "out.csv").exists()


def test_a_clip_from_a_sixteenth_of_the_motion_is_still_read(tmp_path, g1, g1_model):
    """Not every change is damage: a valid short slice in each format reads as written."""
    m = standing_motion(g1, num_frames=4)
    for suffix in (".npz", ".pkl", ".csv"):
        write_motion(tmp_path / f"short{suffix}", dataclasses.replace(m, fps=30.0), g1_model)
        back = read_motion(tmp_path / f"short{suffix}", g1.joint_names, fps=None, csv_fps=30.0)
        np.testing.assert_allclose(back.joint_pos, m.joint_pos, atol=1e-12)
