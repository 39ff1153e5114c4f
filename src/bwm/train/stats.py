"""What the runner logs of a rollout segment, reduced on the device and read once.

Per-step values (rewards, reward terms, episode ends, fallen starts) stay on the device as the
segment is collected; here they are reduced to a few 0-d tensors and copied to the host in one
transfer per iteration, so logging never makes a GPU step wait.
"""

from __future__ import annotations

import torch
from torch import Tensor

from bwm.train.rollout import Segment, episode_totals


def to_host(values: dict[str, Tensor]) -> dict[str, float]:
    """0-d device tensors as floats, read in one transfer (one host synchronisation)."""
    if not values:
        return {}
    numbers = torch.stack([torch.as_tensor(v).float().reshape(()) for v in values.values()])
    return dict(zip(values, numbers.tolist(), strict=True))


def rollout_stats(
    seg: Segment, episode_sums: dict[str, Tensor]
) -> tuple[dict[str, float], dict[str, Tensor]]:
    """Segment means of the reward and of each reward term, and finished episodes' stats.

    Terms come from `info["reward_terms"]`, lengths from `info["episode_steps"]` where done;
    episode sums (rsl_rl's "mean reward") run on across segments. Everything is reduced on
    the device and read by the host once; episode means appear only when one finished.
    """
    d = seg.data
    out: dict[str, Tensor] = {
        "reward/total": d["reward"].mean(),
        "filter/fire_rate": d["fired"].float().mean(),
    }
    terms = [i["reward_terms"] for i in seg.infos if "reward_terms" in i]
    for name in terms[0] if terms else ():
        out[f"reward/{name}"] = torch.stack([t[name] for t in terms]).float().mean()
    # The tracking terms are those with an error (`info["errors"]`): their sum is the
    # tracking reward, which exploration's action-rate penalty does not mask.
    tracked = [
        n
        for n in (seg.infos[0].get("errors", {}) if seg.infos else {})
        if n in (terms[0] if terms else {})
    ]
    per_step = {"return": d["reward"]}
    if tracked:
        out["reward/tracking"] = torch.stack([out[f"reward/{n}"] for n in tracked]).sum()
        per_step["tracking_return"] = torch.stack(
            [sum(t[n] for n in tracked) for t in terms], dim=1
        )
    episodes, episode_sums = _episode_stats(seg, per_step, episode_sums)
    host = to_host(out | episodes | _fallen_stats(seg))
    finished = host.pop("episode/count")
    for name in episodes:
        if name != "episode/count" and finished == 0:
            host.pop(name)
    return host, episode_sums


def _episode_stats(
    seg: Segment, per_step: dict[str, Tensor], sums: dict[str, Tensor]
) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """Means over the episodes that finished in the segment: each sum, and the length.

    Device tensors, with their number as `episode/count` (the means are 0 when it is 0).
    """
    d, out = seg.data, {}
    count = d["done"].sum()
    for name, values in per_step.items():
        total, count, sums[name] = episode_totals(values, d["done"], sums[name])
        out[f"episode/{name}"] = total / count.clamp_min(1)
    if seg.infos and "episode_steps" in seg.infos[0]:
        steps = torch.stack([i["episode_steps"] for i in seg.infos], dim=1)
        length = torch.where(d["done"], steps, 0).sum()
        out["episode/length"] = length.float() / count.clamp_min(1)
    out["episode/count"] = count
    return out, sums


def _fallen_stats(seg: Segment) -> dict[str, Tensor]:
    """Fallen-start episodes that finished in the segment, and those that had recovered."""
    if not seg.infos or "fallen_start" not in seg.infos[0]:
        return {}
    stack = lambda key: torch.stack([i[key] for i in seg.infos], dim=1)  # noqa: E731
    finished = stack("fallen_start") & seg.data["done"]
    return {
        "fallen/episodes": finished.sum(),
        "fallen/recovered": (finished & ~stack("recovering")).sum(),
    }
