"""How `bwm deploy` reacts to each fault `bwm sim-bridge --fault` injects into the state stream.

For each fault (drop, delay, freeze, corrupt, crc, die) the bridge and deploy run on loopback
as processes (`bwm.deploy.dds.loopback.run_pair`): the released distilled checkpoint under
ONNX Runtime tracks a sample clip, and the fault starts `--after-s` seconds after the first
command. Prints, per fault: deploy's exit code, the reason it gave, the time from the fault's
onset (the bridge's clock) to the damping command (deploy's; one machine, one clock), whether
any traceback was printed, the policy steps and the states deploy counted as lost. Loopback
only; each run is bounded in time.

    .venv/bin/python benchmarks/deploy_faults.py [--clip NAME] [--after-s 1.5] [--duration-s 4]
        [--faults drop delay freeze corrupt crc die]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from bwm.deploy.dds.loopback import run_pair
from bwm.motion.samples import fetch_samples

PRETRAINED = Path(__file__).parents[1] / "src/bwm/pretrained/g1_distilled_holosoma_wbt.pt"
FAULTS = ("drop", "delay", "freeze", "corrupt", "crc", "die")


def main() -> None:
    """Run every fault once and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="idle_turn_270_001__A048")
    ap.add_argument("--after-s", type=float, default=1.5)
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--faults", nargs="+", default=list(FAULTS), choices=FAULTS)
    args = ap.parse_args()
    clip = fetch_samples().root / f"{args.clip}.npz"
    rows = []
    for i, kind in enumerate(args.faults):
        r = run_pair(
            PRETRAINED,
            clip,
            domain_id=150 + i,
            duration_s=args.duration_s,
            bridge_args=("--fault", kind, "--fault-after-s", str(args.after_s)),
            deploy_args=("--ramp-s", "0", "--overrun-ticks", "50"),
        )
        onset = re.search(r"fault \w+ on at ([0-9.]+)", r.bridge_out)
        tripped = r.report.get("fault_time_unix")
        react = (
            f"{(tripped - float(onset.group(1))) * 1e3:.0f}"
            if onset is not None and tripped is not None
            else "-"
        )
        tb = "Traceback" in r.deploy_out
        reason = r.report.get("fault") or "(kept running)"
        rows.append(
            (
                kind,
                r.deploy_rc,
                reason,
                react,
                tb,
                r.report.get("policy_steps"),
                r.report.get("lost_states"),
            )
        )
        print(rows[-1], flush=True)
    print("\n| fault | exit | reason | onset to damping (ms) | traceback | steps | lost states |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(str(v) for v in row) + " |")


if __name__ == "__main__":
    main()
