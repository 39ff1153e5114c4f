"""Two CPU processes with gloo keep identical parameters while stepping different envs."""

from __future__ import annotations

import torch
import torch.distributed as tdist
import torch.multiprocessing as mp
from tests.train.test_runner import _cfg
from tests.train.toy_env import CRITIC, ToyEnv

from bwm.train.factory import build_policy
from bwm.train.runner import Runner


def _worker(rank: int, init: str, out_dir: str) -> None:
    from pathlib import Path

    tdist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    torch.set_num_threads(1)
    cfg = _cfg(Path(out_dir), iterations=3, save_interval=10)
    torch.manual_seed(100 + rank)  # different initial weights: rank 0's are broadcast
    env = ToyEnv(cfg.num_envs, seed=rank)  # each rank steps its own envs
    runner = Runner(cfg, env, build_policy(cfg, CRITIC))
    runner.learn()
    flat = torch.cat([p.detach().flatten() for p in runner.policy.parameters()])
    torch.save({"params": flat, "obs": runner.obs["window"]}, f"{out_dir}/rank{rank}.pt")
    tdist.destroy_process_group()


def test_two_gloo_ranks_stay_identical(tmp_path):
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(_worker, args=(init, str(tmp_path)), nprocs=2, join=True)
    a, b = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert torch.equal(a["params"], b["params"])
    assert not torch.equal(a["obs"], b["obs"])  # they really trained on different data
    assert (tmp_path / "run" / "model_000003.pt").is_file()  # rank 0 saved
