"""The live loop (`bwm serve`'s) against an abusive client on loopback, next to a clean run.

A client process streams a real sample clip at 50 Hz over the WebSocket (with the token
handshake) for `--duration-s`. The clean run sends only that. The abuse run also sends, on the
same connection, one garbage message of a known kind every 5th frame, a flood of junk at
1,000 messages/s for 5 s, an oversized message (which closes the connection; the client
reconnects), and a deliberate disconnect for 0.5 s (the loop holds, then resumes on the
reconnect with a fresh `seq`); an intruder without the token tries ten times. Paper-size BWM,
untrained weights (timing does not depend on them), one torch thread. The server runs where
`bwm serve` runs it: in a process of its own (`--stream-in process`), or in threads of the
loop's process (`--stream-in thread`, for comparison).

Prints, per run: overruns after warm-up, holds, the step's p50 / p99 and its read_command
stage's (the loop's share of the stream), the periods between due times the tick used
(`--tick`: arrival ticks, the phase-locked or the fixed clock) and how many were under the
minimum period (none may be: a flood must not make the loop step faster), the drops by
reason, whether every message the client sent was counted (accepted + dropped = sent; an
"overflow" drop is a frame accepted, then displaced by newer ones, so it is not added), and
whether the stream process was still alive at the end. Asserts nothing about timing. Loopback
only; every phase is bounded in time.

    .venv/bin/python benchmarks/live_abuse.py [--duration-s 60] [--repeats 2] [--clip NAME]
        [--tick arrival|phase|clock] [--stream-in process|thread]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from bwm.controller import Controller
from bwm.deploy.loop import LiveLoop, LoopCfg
from bwm.deploy.plant import SimPlant
from bwm.deploy.sources import WebSocketSource
from bwm.deploy.stream_process import ProcessSource, websocket_source
from bwm.deploy.tick import TickCfg, TickMode
from bwm.deploy.timing import STAGES
from bwm.model import BehaviorWorldModel, ModelCfg
from bwm.motion.io import read_motion
from bwm.motion.samples import fetch_samples
from bwm.robots import get_robot

TOKEN = "benchmark-token"

CLIENT = textwrap.dedent(
    """
    import json, math, sys, time
    import numpy as np
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    url, token, clip, duration, abuse, flood_hz, flood_s = sys.argv[1:8]
    duration, flood_hz, flood_s = float(duration), float(flood_hz), float(flood_s)
    abuse = abuse == "1"
    with np.load(clip) as f:
        pos, quat, joints = f["root_pos"].tolist(), f["root_quat"].tolist(), f["joint_pos"].tolist()
    sent = {"frames": 0, "garbage": 0, "flood": 0, "oversized": 0, "hello": 0}
    good = lambda s, i: json.dumps({"type": "frame", "seq": s, "root_pos": pos[i],
                                    "root_quat": quat[i], "joint_pos": joints[i]})
    garbage = ["{not json", "[1, 2]", '{"type": "dance"}', '{"type": "frame", "seq": 1}',
               json.dumps({"type": "frame", "seq": 10**9, "root_pos": [0, 0]}),
               '{"type": "r_safe", "value": -1}', b"binary"]
    def hello(ws):
        ws.send(json.dumps({"type": "hello", "token": token})); sent["hello"] += 1
    def intruder():
        for _ in range(10):
            with connect(url) as ws:
                ws.send(good(0, 0))
                try: ws.recv(timeout=2)
                except (ConnectionClosed, TimeoutError): pass
    ws = connect(url); hello(ws)
    start = time.perf_counter(); tick = start; seq = 0; n = 0
    flood_at, over_at, gap_at = 0.3 * duration, 0.55 * duration, 0.75 * duration
    done = set()
    while time.perf_counter() - start < duration:
        t = time.perf_counter() - start
        if abuse and "over" not in done and t >= over_at:
            done.add("over"); ws.send("x" * 70000); sent["oversized"] += 1
            try: ws.recv(timeout=2)
            except (ConnectionClosed, TimeoutError): pass
            ws = connect(url); hello(ws); seq = 0
        if abuse and "gap" not in done and t >= gap_at:
            done.add("gap"); ws.close(); time.sleep(0.5)
            ws = connect(url); hello(ws); seq = 0; tick = time.perf_counter()
        if abuse and "intruder" not in done and t >= 0.2 * duration:
            done.add("intruder"); intruder()
        ws.send(good(seq, n % len(pos))); sent["frames"] += 1; seq += 1; n += 1
        if abuse and n % 5 == 0:
            ws.send(garbage[(n // 5) % len(garbage)]); sent["garbage"] += 1
        if abuse and flood_at <= t < flood_at + flood_s:
            # flood_hz junk messages a second: 20 ms worth per frame
            for _ in range(int(flood_hz * 0.02)):
                ws.send('{"type": "frame", "seq": -1}'); sent["flood"] += 1
        tick += 0.02
        time.sleep(max(0.0, tick - time.perf_counter()))
    time.sleep(0.3)
    ws.close()
    print(json.dumps(sent))
    """
)
MESSAGE_KINDS = ("frames", "garbage", "flood", "oversized")
"""What the client sent through `receive` (its token greetings are read before, uncounted)."""
CONNECTION_REASONS = ("auth", "replaced", "too_many_connections")
"""Reasons that count connections, not messages."""


@dataclass(frozen=True, kw_only=True)
class Args:
    """Benchmark options."""

    duration_s: float = 60.0
    """Stream length of each run (clean, then abuse); the clip is looped if shorter."""
    clip: str = "fallAndGetUp1_subject1"
    """Sample clip name (`bwm data samples`)."""
    flood_hz: float = 1000.0
    """Junk messages per second during the flood."""
    flood_s: float = 5.0
    """Flood length (started at 30% of the run)."""
    threads: int = 1
    """Torch threads."""
    stream_in: Literal["process", "thread"] = "process"
    """Where the server runs (`bwm serve --stream-in`)."""
    repeats: int = 1
    """Clean and abuse runs, alternating, this many times each."""
    tick: Literal["arrival", "phase", "clock"] = "phase"
    """When the loop steps (`bwm serve --tick`): on a new frame's arrival, on the phase-locked
    clock, or on the fixed clock."""


def _clip_file(args: Args, folder: Path) -> Path:
    corpus = fetch_samples()
    entry = next(c for c in corpus.clips if c.name == args.clip)
    m = read_motion(corpus.path(entry.motion), get_robot("g1").joint_names, fps=50.0)
    path = folder / "clip.npz"
    np.savez(path, root_pos=m.root_pos_w, root_quat=m.root_quat_w, joint_pos=m.joint_pos)
    return path


def run(args: Args, clip: Path, abuse: bool) -> dict:
    """One run of the loop against the client; its figures."""
    robot = get_robot("g1")
    plant = SimPlant(robot)
    plant.set_pose(plant.stand_qpos())
    torch.manual_seed(0)
    controller = Controller(BehaviorWorldModel(ModelCfg()).eval(), 3.0)
    if args.stream_in == "process":
        source = ProcessSource(websocket_source(robot.num_joints, port=0, token=TOKEN))
    else:
        source = WebSocketSource(robot.num_joints, port=0, token=TOKEN)
    cfg = LoopCfg(max_duration_s=args.duration_s + 3.0, tick=TickCfg(mode=TickMode(args.tick)))
    loop = LiveLoop(controller, source, plant, cfg)
    argv = [source.url, TOKEN, str(clip), str(args.duration_s), "1" if abuse else "0"]
    argv += [str(args.flood_hz), str(args.flood_s)]
    client = subprocess.Popen(
        [sys.executable, "-c", CLIENT, *argv], stdout=subprocess.PIPE, text=True
    )
    # The loop stops on its own at max_duration_s; stop it earlier once the client is done.
    threading.Thread(target=lambda: (client.wait(), loop.stop("client done")), daemon=True).start()
    report = loop.run()
    out, _ = client.communicate(timeout=args.duration_s + 60)
    alive = getattr(source, "alive", True)
    loop.close()  # closes the source: its counts are final
    plant.close()
    skip, n = loop.cfg.warmup_steps, loop.log.count
    step_s = loop.log.compute_s[skip:n]
    read_s = loop.log.stage_s[skip:n, STAGES.index("read_command")]
    period_ms = 1e3 * loop.log.period_s[skip : n - 1]
    sent = json.loads(out.strip().splitlines()[-1]) if client.returncode == 0 else {}
    rejected = dict(source.stats.rejected)
    not_added = (*CONNECTION_REASONS, "overflow")
    counted = source.stats.accepted + sum(v for k, v in rejected.items() if k not in not_added)
    return {
        "read_p50_ms": 1e3 * float(np.percentile(read_s, 50)),
        "read_p99_ms": 1e3 * float(np.percentile(read_s, 99)),
        "period_ms": (float(period_ms.min()), float(period_ms.max())),
        "too_close": int((period_ms < 1e3 * cfg.tick.min_period_s - 1e-6).sum()),
        "alive": alive,
        "overruns": report.overruns_after_warmup,
        "holds": report.hold_events,
        "steps": report.steps,
        "p50_ms": 1e3 * float(np.percentile(step_s, 50)),
        "p99_ms": 1e3 * float(np.percentile(step_s, 99)),
        "rejected": rejected,
        "sent": sent,
        "uncounted": sum(sent.get(k, 0) for k in MESSAGE_KINDS) - counted,
        "client_rc": client.returncode,
    }


def _print(name: str, r: dict) -> None:
    print(
        f"{name:>5}: steps {r['steps']}, overruns after warm-up {r['overruns']}, holds "
        f"{r['holds']}, step p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, client exit "
        f"{r['client_rc']}"
    )
    lo, hi = r["period_ms"]
    print(
        f"       read_command p50 {r['read_p50_ms']:.3f} ms, p99 {r['read_p99_ms']:.3f} ms; "
        f"periods {lo:.2f}-{hi:.2f} ms ({r['too_close']} under the minimum); stream process "
        f"alive at the end: {r['alive']}"
    )
    print(f"       sent {r['sent']}")
    print(f"       dropped by reason {dict(sorted(r['rejected'].items()))}")
    print(f"       messages sent but not counted: {r['uncounted']}")


def main(args: Args) -> None:
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        clip = _clip_file(args, Path(tmp))
        before = os.getloadavg()
        pairs = [(run(args, clip, False), run(args, clip, True)) for _ in range(args.repeats)]
        after = os.getloadavg()
    print(
        f"clip {args.clip}, {args.duration_s:g} s per run, torch threads {args.threads}, "
        f"stream in {args.stream_in}, {args.tick} tick"
    )
    print(f"load average before {before[0]:.2f} / after {after[0]:.2f} on {os.cpu_count()} cores")
    for clean, abused in pairs:
        _print("clean", clean)
        _print("abuse", abused)
        print(
            f"overruns beyond the clean run: {abused['overruns'] - clean['overruns']}, "
            f"p99 ratio abuse/clean {abused['p99_ms'] / clean['p99_ms']:.2f}"
        )


if __name__ == "__main__":
    main(tyro.cli(Args))
