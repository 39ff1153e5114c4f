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


def _resuming_worker(rank: int, init: str, out_dir: str, iterations: int, resume: str) -> None:
    from pathlib import Path

    tdist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    torch.set_num_threads(1)
    cfg = _cfg(Path(out_dir), iterations=iterations, save_interval=2)
    torch.manual_seed(100 + rank)
    runner = Runner(cfg, ToyEnv(cfg.num_envs, seed=rank), build_policy(cfg, CRITIC))
    if resume:
        runner.resume(Path(resume))
    runner.learn()
    flat = torch.cat([p.detach().flatten() for p in runner.policy.parameters()])
    torch.save({"params": flat, "obs": runner.obs["window"]}, f"{out_dir}/rank{rank}.pt")
    tdist.destroy_process_group()


def test_two_gloo_ranks_resume_each_its_own_episodes(tmp_path):
    def spawn(name: str, iterations: int, resume: str = "") -> list[dict]:
        out = tmp_path / name
        out.mkdir()
        init = f"file://{out / 'rendezvous'}"
        mp.spawn(_resuming_worker, args=(init, str(out), iterations, resume), nprocs=2)
        return [torch.load(out / f"rank{r}.pt") for r in (0, 1)]

    straight = spawn("a", 4)
    spawn("b", 2)
    assert (tmp_path / "b" / "run" / "model_000002.rank1.pt").is_file()
    resumed = spawn("c", 4, str(tmp_path / "b" / "run" / "model_000002.pt"))
    for s, r in zip(straight, resumed, strict=True):
        assert torch.equal(s["params"], r["params"])
        assert torch.equal(s["obs"], r["obs"])  # each rank continued its own episodes
