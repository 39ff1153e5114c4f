"""What passes each criterion: the trivial rows beside the trackers, split by split.

A metric is only as good as what it refuses. This prints, for every split of a split folder,
the SR under each criterion (bwm's, SONIC's, Humanoid-GPT's) and the first failing term of
bwm's criterion counted over clips, for:

- the reference replayed kinematically (joint angles clipped to the robot's limits, body poses
  by forward kinematics, no physics): what a perfect tracker would score; it must pass
  everything it can (on OOD: survive);
- every policy of a `bwm eval` run (`eval_clips.json`: `stand`, `hold`, the teacher, a
  checkpoint), as they were scored.

Usage:

    .venv/bin/python benchmarks/what_passes.py --split-dir runs/demo/splits \
        --eval-json runs/demo/eval/eval_clips.json
"""

from __future__ import annotations

import argparse
import collections
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bwm.eval.config import EvalCfg
from bwm.eval.ood import plausible_body_pos_w
from bwm.eval.replay import track
from bwm.eval.rollout import score
from bwm.eval.splits import SPLITS, load_split
from bwm.motion.io import read_motion
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.state import BodyIndex

SR_KEYS = {"bwm": "success", "sonic": "success_sonic", "humanoid-gpt": "success_humanoid_gpt"}
REPLAY = "reference replayed (kinematic)"


def replay_rows(split_dir: Path, split: str, rm: RobotModel, cfg: EvalCfg) -> list[dict]:
    """The kinematic replay of every clip of `split`, scored as a rollout would be."""
    corpus, _ = load_split(split_dir, split)
    lo, hi = rm.joint_range_rad[:, 0], rm.joint_range_rad[:, 1]
    rows = []
    for clip in corpus.clips:
        path = corpus.path(clip.motion)
        ref = read_motion(path, rm.robot.joint_names)
        robot = replace(ref, joint_pos=np.clip(ref.joint_pos, lo, hi))
        r, f = track(rm, robot), track(rm, ref)
        data = {f"robot_{k}": v[None] for k, v in r.items()}
        data |= {f"ref_{k}": v[None] for k, v in f.items()}
        t = ref.num_frames
        data["fired"], data["m2"] = torch.zeros(1, t, dtype=torch.bool), torch.zeros(1, t)
        data["valid"] = torch.ones(1, t, dtype=torch.bool)
        if split == "ood":
            pos = plausible_body_pos_w(path, rm)
            data["plausible_body_pos_w"] = torch.as_tensor(pos, dtype=torch.float32)[None]
        row = score(data, split, cfg, BodyIndex.of(rm.robot), 1.0 / ref.fps)[0]
        rows.append({"clip": clip.name, "policy": REPLAY, "split": split, **row})
    return rows


def summary(rows: list[dict]) -> dict[str, str]:
    """SR under each criterion and bwm's first failing terms, over `rows` of one split."""
    if not rows:
        return {"SR bwm / SONIC / H-GPT (%)": "-", "first failure (bwm)": "-"}
    sr = [100.0 * np.mean([r.get(k, 0.0) for r in rows]) for k in SR_KEYS.values()]
    terms = collections.Counter(r.get("failed_term") or "passed" for r in rows)
    return {
        "SR bwm / SONIC / H-GPT (%)": " / ".join(f"{x:.0f}" for x in sr),
        "first failure (bwm)": ", ".join(f"{t} {n}" for t, n in terms.most_common()),
    }


def main() -> None:
    """Print one table per split."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split-dir", type=Path, required=True)
    ap.add_argument("--eval-json", type=Path, required=True, help="eval_clips.json of bwm eval")
    args = ap.parse_args()
    rm = RobotModel.build(get_robot("g1"))
    cfg = EvalCfg()
    evaluated = json.loads(args.eval_json.read_text())
    rows = evaluated["rows"] if isinstance(evaluated, dict) else evaluated
    for split in SPLITS:
        by_policy: dict[str, list[dict]] = {REPLAY: replay_rows(args.split_dir, split, rm, cfg)}
        for r in rows:
            if r.get("split") == split:
                by_policy.setdefault(r["policy"], []).append(r)
        table = [{"policy": p, "clips": str(len(rs)), **summary(rs)} for p, rs in by_policy.items()]
        print(f"\n{split}:")
        print(markdown_table(list(table[0]), [list(t.values()) for t in table]))


if __name__ == "__main__":
    main()
