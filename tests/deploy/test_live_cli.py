"""`bwm play` end to end on a real sample clip, in real time, with a recording."""

from __future__ import annotations

import sys

import pytest

from bwm.cli.play import LiveOptions, play


@pytest.mark.samples
def test_play_a_sample_prints_stage_timings(
    samples, checkpoint_path, capsys, monkeypatch, one_thread
):
    import io

    clip = samples.path(samples.clips[0].motion)
    monkeypatch.setattr(sys, "stdin", io.StringIO("2.0\n"))
    assert play(checkpoint_path, motion=clip, live=LiveOptions(duration_s=2.0)) == 0
    out = capsys.readouterr().out
    assert "p50 ms" in out and "p99 ms" in out
    for stage in (
        "read_command",
        "build_window",
        "encoder",
        "filter",
        "transformer",
        "pd",
        "physics",
    ):
        assert stage in out
    assert "R_safe -> 2 from the next step" in out
    assert "steps 100" in out or "steps 99" in out or "ticks skipped" in out


def test_play_records_a_video(
    standing_file, checkpoint_path, tmp_path, capsys, monkeypatch, one_thread
):
    import io

    from bwm.deploy.render import RenderError, select_gl_backend

    try:
        select_gl_backend()
    except RenderError as exc:
        pytest.skip(str(exc))
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    out, still = tmp_path / "play.mp4", tmp_path / "play.png"
    live = LiveOptions(duration_s=0.3)
    assert play(checkpoint_path, motion=standing_file, live=live, record=out, still=still) == 0
    assert out.is_file() and out.stat().st_size > 0
    assert f"wrote {out} and {still}" in capsys.readouterr().out
    import imageio.v3 as iio

    frames, picture = iio.imread(out, index=None), iio.imread(still)
    # The still is the video's middle frame (up to the video codec's loss).
    middle = frames[len(frames) // 2].astype(float)
    assert picture.shape == middle.shape and abs(picture - middle).mean() < 8.0


def test_serve_runs_a_stream_and_reports(
    checkpoint_path, capsys, monkeypatch, one_thread, connect_when_listening
):
    import io
    import json
    import socket
    import threading
    import time

    from bwm.cli.play import serve
    from bwm.robots import get_robot

    with socket.socket() as s:  # a free loopback port for the command stream
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    result = {}
    args = {"port": port, "viewer_port": None, "live": LiveOptions(duration_s=2.5)}
    thread = threading.Thread(target=lambda: result.update(rc=serve(checkpoint_path, **args)))
    thread.start()
    g1 = get_robot("g1")
    frame = {
        "type": "frame",
        "root_pos": [0.0, 0.0, g1.default_root_height_m],
        "root_quat": [1.0, 0.0, 0.0, 0.0],
        "joint_pos": g1.default_joint_pos_rad.tolist(),
    }
    ws = connect_when_listening(port, 10)
    with ws:
        for seq in range(40):
            ws.send(json.dumps({**frame, "seq": seq}))
            time.sleep(0.02)
    thread.join(timeout=30)
    out = capsys.readouterr().out
    assert result == {"rc": 0}
    assert "running: policy running" in out and "hold: stream stopped" in out
    assert "p99 ms" in out and "(phase tick)" in out  # `--tick auto` for robot frames


def test_play_and_serve_take_the_same_live_options(capsys):
    import dataclasses

    import pytest

    from bwm.cli import main

    flags = {f"--{f.name.replace('_', '-')}" for f in dataclasses.fields(LiveOptions)}
    for command in ("play", "serve"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert all(flag in text for flag in flags), command
    with pytest.raises(ValueError, match="rt_priority"):
        LiveOptions(rt_priority=120)


def test_serve_offers_the_three_ticks_and_auto(capsys):
    import pytest

    from bwm.cli import main

    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = capsys.readouterr().out
    assert "--tick {auto,arrival,phase,clock}" in text
    with pytest.raises(SystemExit):
        main(["serve", "ckpt.pt", "--tick", "sometimes"])


def test_a_core_not_available_is_refused_before_anything_loads(tmp_path):
    import pytest

    from bwm.cli.play import play, serve
    from bwm.deploy.cores import available_cores
    from bwm.errors import BwmInputError

    live = LiveOptions(cpu=max(available_cores()) + 1000)
    missing = tmp_path / "none.pt"  # never opened: the core is checked first
    with pytest.raises(BwmInputError, match="--cpu"):
        play(missing, motion=missing, live=live)
    with pytest.raises(BwmInputError, match="--cpu"):
        serve(missing, live=live, viewer_port=None)
