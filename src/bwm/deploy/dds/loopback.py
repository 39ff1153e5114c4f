"""A sim bridge and `bwm deploy` on loopback, in processes of their own (tests, benchmarks).

`run_pair` starts `bwm sim-bridge` in a process, waits until it serves, runs `bwm deploy`
against it in another process (its figures in a JSON report), then stops the bridge and reads
its record (`bwm.cli.deploy.play_qpos` is the in-process `bwm play` beside it). Every process
has a time limit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class PairResult:
    """What one bridge-and-deploy run gave."""

    deploy_rc: int
    deploy_out: str
    bridge_out: str
    report: dict
    """`bwm deploy --report-json` (empty when it wrote none)."""
    robot_qpos: np.ndarray
    """The bridge's record: qpos (T, nq) at each control period from the first command."""
    deploy_wall_s: float
    """Seconds from starting deploy to its exit (start-up included)."""


def _bwm(*args: str) -> list[str]:
    return [sys.executable, "-m", "bwm", *args]


def run_pair(
    checkpoint: Path,
    motion: Path,
    *,
    domain_id: int,
    duration_s: float,
    physics: str = "training",
    bridge_args: tuple[str, ...] = (),
    deploy_args: tuple[str, ...] = (),
    timeout_s: float = 240.0,
) -> PairResult:
    """Bridge and deploy on `lo` in domain `domain_id` (module docstring)."""
    tmp = Path(tempfile.mkdtemp(prefix="bwm-dds-"))
    record, report = tmp / "record.npz", tmp / "report.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    bridge = subprocess.Popen(
        _bwm(
            "sim-bridge",
            "--interface", "lo",
            "--domain-id", str(domain_id),
            "--motion", str(motion),
            "--checkpoint", str(checkpoint),
            "--physics", physics,
            "--duration-s", str(timeout_s),
            "--record", str(record),
            *bridge_args,
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )  # fmt: skip
    assert bridge.stdout is not None  # stdout=PIPE
    try:
        lines = []
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            line = bridge.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "waiting for rt/lowcmd" in line:
                break
        t0 = time.monotonic()
        done = subprocess.run(
            _bwm(
                "deploy", str(checkpoint),
                "--interface", "lo",
                "--domain-id", str(domain_id),
                "--motion", str(motion),
                "--duration-s", str(duration_s),
                "--no-keyboard",
                "--report-json", str(report),
                *deploy_args,
            ),
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
        )  # fmt: skip
        wall = time.monotonic() - t0
    finally:
        if bridge.poll() is None:
            bridge.send_signal(2)
        try:
            rest, _ = bridge.communicate(timeout=20.0)
        except subprocess.TimeoutExpired:
            bridge.kill()
            rest, _ = bridge.communicate()
    qpos = np.load(record)["qpos"] if record.exists() else np.zeros((0, 0))
    return PairResult(
        deploy_rc=done.returncode,
        deploy_out=done.stdout + done.stderr,
        bridge_out="".join(lines) + (rest or ""),
        report=json.loads(report.read_text()) if report.exists() else {},
        robot_qpos=qpos,
        deploy_wall_s=wall,
    )
