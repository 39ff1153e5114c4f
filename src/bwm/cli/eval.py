"""`bwm eval`, `bwm eval build-splits`, `bwm sweep`: paper 4.1, Table 3 and Figure 6."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Literal

from bwm.cli import eval_setup as es
from bwm.errors import BwmInputError
from bwm.eval import leak
from bwm.eval.config import CRITERIA, EvalCfg
from bwm.eval.policy import HOLD
from bwm.eval.report import (
    PAPER_SPLIT_CLIPS,
    perturb_table,
    summarize,
    sweep_plot,
    table3,
    write_rows,
)
from bwm.eval.rollout import evaluate
from bwm.eval.splits import SPLITS, SplitCfg, build_splits, load_split, read_meta, write_meta
from bwm.filter import R_SAFE
from bwm.motion.corpus import load_corpus
from bwm.sim.scene import SceneCfg


def build_splits_cmd(
    corpus: Path,
    /,
    out: Path,
    seed: int = 0,
    standard_fraction: float = 0.25,
    terrain_fraction: float = 0.25,
    physics: str = "eval",
    train_seed: int = 0,
) -> int:
    """Write the Standard, Terrain, OOD and Fall manifests (and the training remainder).

    An unreadable clip is reported and left out, the others are split (exit code 1).

    Args:
        corpus: Corpus manifest.
        out: Folder for the split manifests and the OOD clips.
        seed: Seed of the hold-outs (at 0 the sample corpus's groups keep their pinned side),
            the OOD generators and the Fall bank.
        standard_fraction: Expected fraction of flat groups held out as Standard.
        terrain_fraction: Expected fraction of each terrain label's groups held out as Terrain.
        physics: Physics profile the Fall bank is settled in (that of `bwm eval`).
        train_seed: Seed of the training run whose fallen bank the Fall bank must not share.
    """
    skipped = []

    def report(name: str, exc: BwmInputError) -> None:
        skipped.append(name)
        print(f"skipped {name}: {exc}")

    cfg = SplitCfg(
        seed=seed, standard_fraction=standard_fraction, terrain_fraction=terrain_fraction
    )
    splits = build_splits(load_corpus(corpus), out, cfg, on_skip=report)
    meta = read_meta(out)
    meta["fall_bank"] = es.fall_banks(es.physics(physics), seed, train_seed)
    write_meta(out, meta)
    print_split_sizes(meta)
    if not splits["standard"].clips:
        print("no group drawn for Standard at this seed and fraction: try another --seed")
    if meta["terrain_not_held_out"]:
        print(f"terrain labels with one clip, kept for training: {meta['terrain_not_held_out']}")
    print(f"Fall bank: stream {es.EVAL_BANK_STREAM}, shares no pose with training's (by qpos)")
    print(
        f"wrote {out / 'splits.json'}"
        + (f" ({len(skipped)} unreadable clips left out)" if skipped else "")
    )
    return 1 if skipped else 0


def print_split_sizes(meta: dict) -> None:
    """Clips, groups and seconds of each split and of training, beside the paper's counts."""
    for name, size in meta["sizes"].items():  # the four splits, then training
        paper = PAPER_SPLIT_CLIPS.get(name)
        print(
            f"{name:9} {size['clips']:4d} clips {size['groups']:4d} groups "
            f"{size['seconds']:7.1f} s" + (f"   (paper: {paper} clips)" if paper else "")
        )


def _parse_splits(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in SPLITS]
    if unknown:
        raise BwmInputError(None, f"unknown split(s) {unknown}", f"choose from {', '.join(SPLITS)}")
    return names


def _criteria(choice: str) -> tuple[str, ...]:
    return CRITERIA if choice == "all" else (choice,)


def _notes(
    cfg: EvalCfg,
    scene: SceneCfg,
    split_meta: dict,
    warnings: list[str],
    empty: list[str],
    criteria: tuple[str, ...] = CRITERIA,
) -> list[str]:
    kept = split_meta.get("terrain_not_held_out") or []
    lines = [
        f"Criterion {name}: {', '.join(f'{k} {v}' for k, v in th.items())}."
        for name, th in cfg.criteria().items()
        if name in criteria
    ]
    lines += [
        f"Physics: profile {scene.profile!r} ({scene.actuation} actuation, "
        f"{1 / scene.timestep_s:.0f} Hz physics, {scene.cone} cones, "
        f"{scene.solver_iterations} solver iterations, contacts use the "
        + (
            f"floor's friction {scene.floor_friction}"
            if scene.contact_friction == "ground"
            else "robot's friction"
        )
        + f", action latency {1000 * scene.action_latency_s:g} ms), MuJoCo C.",
    ]
    if kept:
        lines.append(f"Terrain labels not held out (one clip each, kept for training): {kept}.")
    if empty:
        lines.append(f"No clips in split(s) {empty} of this split folder: not evaluated.")
    return lines + [f"WARNING: {w}" for w in warnings]


def _trained_in(scenes: dict[str, SceneCfg]) -> tuple[dict, list[str]]:
    """What each policy trained in, and a warning for each evaluated in that same physics."""
    trained, warnings = {}, []
    for spec, scene in scenes.items():
        info = es.trained_in(spec)
        trained[spec] = info
        if info is not None and es.same_physics(info["physics"], scene):
            warnings.append(
                f"{spec} trained in the physics it is evaluated in ({scene.profile!r}, "
                f"{info['simulator']}): this is not a sim-to-sim test"
            )
    return trained, warnings


def _unique(name: str, taken: dict) -> str:
    out, k = name, 2
    while out in taken:
        out, k = f"{name} #{k}", k + 1
    return out


def run_eval(
    policies: list[str],
    split_dir: Path,
    splits: list[str],
    cfg: EvalCfg,
    out: Path,
    physics: str = "eval",
    perturb: bool = False,
    criteria: tuple[str, ...] = CRITERIA,
) -> dict[str, dict[str, list[dict]]]:
    """Evaluate each policy on each split; print Table 3; write per-clip CSV and JSON.

    `hold` is always among the rows. With `perturb` the Standard split is also played under
    random pelvis pushes (`cfg.push_seeds` per clip) and the falls are printed per policy.
    Every clip is judged by every criterion; `criteria` are the SR columns printed.
    """
    # The split folder first: a bad one is refused before any policy or worker is built.
    split_meta = read_meta(split_dir)
    corpora = {s: load_split(split_dir, s)[0] for s in {*splits, *(["standard"] * perturb)}}
    policies = [HOLD, *(p for p in policies if p != HOLD)]
    scene = es.physics(physics)  # of a policy with no run configuration (hold, peers)
    factories = {spec: es.policy_factory(spec, cfg.r_safe) for spec in policies}
    # Each policy in the scene it trained in (control period, window), under the profile.
    envs = {spec: es.policy_env_factory(spec, physics, cfg.seed) for spec in policies}
    trained, warnings = _trained_in({spec: sc for spec, (_, sc) in envs.items()})
    overlap = {spec: leak.policy_overlap(spec, corpora) for spec in policies}
    for line in leak.overlap_notes(overlap):
        if line.startswith("WARNING"):
            print(line, file=sys.stderr)
    for w in warnings:
        print(f"WARNING: {w}", file=sys.stderr)
    results: dict[str, dict[str, list[dict]]] = {}
    pushed: dict[str, list[dict]] = {}
    names: dict[str, str] = {}
    empty = [s for s in splits if not corpora[s].clips]
    for spec, make_policy in factories.items():
        make_env = envs[spec][0]
        per_split: dict[str, list[dict]] = {}
        for split in splits:
            if corpora[split].clips:
                per_split[split] = evaluate(make_env, make_policy, corpora[split], split, cfg)
        name = _unique(
            per_split[next(iter(per_split))][0]["policy"] if per_split else spec, results
        )
        names[spec] = name
        results[name] = per_split
        if perturb:
            standard = corpora["standard"]
            pushed[name] = evaluate(make_env, make_policy, standard, "standard", cfg, perturb=True)
    # Clips the policy trained on (its checkpoint's record), flagged per row and in the notes.
    overlaps = {names[s]: overlap[s] for s in policies}
    for name, overlap_of in overlaps.items():
        marked = [*results[name].items(), ("standard", pushed.get(name, []))]
        for split, rows in marked:
            for row in rows:
                row["in_training"] = bool(overlap_of and row["clip"] in overlap_of.get(split, {}))
    notes = _notes(cfg, scene, split_meta, warnings, empty, criteria)
    notes += leak.overlap_notes(overlaps)
    print(table3(results, notes, paper_rows=True, criteria=criteria))
    if perturb:
        print(f"\nStandard split under pelvis pushes ({cfg.push_seeds} seeds per clip):")
        print(perturb_table(pushed, criteria))
    meta = {
        "physics": asdict(scene),
        "simulator": "mujoco",
        "thresholds": cfg.thresholds(),
        "criteria": cfg.criteria(),
        "criteria_shown": list(criteria),
        "policies": {
            names[s]: {"spec": s, "trained_in": trained[s], "physics": asdict(envs[s][1])}
            for s in policies
        },
        "warnings": warnings,
        "in_training": overlaps,
        "splits": split_meta,
    }
    rows = dict(results)
    if perturb:
        for name, clips in pushed.items():
            rows.setdefault(name, {})["standard_perturbed"] = clips
    csv_path, json_path = write_rows(rows, out, meta)
    print(f"per-clip rows: {csv_path}, {json_path}; run record: {out / 'eval.json'}")
    return results


def eval_cmd(
    policies: list[str],
    /,
    split_dir: Path,
    splits: str = "standard,terrain,ood,fall",
    r_safe: float = R_SAFE,
    workers: int = 2,
    out: Path = Path("runs/eval"),
    backend: Literal["local", "ray"] = "local",
    physics: Literal["eval", "training"] = "eval",
    perturb: bool = False,
    push_seeds: int = 5,
    criterion: Literal["all", "bwm", "sonic", "humanoid-gpt"] = "all",
) -> int:
    """Score policies on the splits of `bwm eval build-splits`, in MuJoCo on the CPU.

    Args:
        policies: `hold`, peer trackers by name (`holosoma-wbt`, after `bwm data peers`) and
            checkpoints from `bwm train` (BWM or MLP baseline); `hold` is always evaluated.
        split_dir: Folder written by `bwm eval build-splits`.
        splits: Comma-separated subset of standard, terrain, ood, fall.
        r_safe: Filter radius of BWM checkpoints (inf: filter off).
        workers: Processes (or Ray tasks).
        out: Folder for the per-clip CSV and JSON and the run record `eval.json`.
        backend: A local process pool, or Ray (`RAY_ADDRESS` names a cluster).
        physics: "eval" (explicit PD torques at 1 kHz, elliptic cones, the floor's friction
            0.7 on every contact, a 5 ms action latency: a physics no policy trained in) or
            "training" (the training simulator's).
        perturb: Also play the Standard split under random pelvis pushes and report falls.
        push_seeds: Push schedules per clip with --perturb.
        criterion: Whose SR Table 3 prints: bwm's, SONIC's, Humanoid-GPT's, or all three (ours
            first). Every criterion is computed either way (they are cheap next to the
            rollouts) and every per-clip row carries all three verdicts.
    """
    cfg = EvalCfg(r_safe=r_safe, workers=workers, backend=backend, push_seeds=push_seeds)
    split_names = _parse_splits(splits)
    run_eval(policies, split_dir, split_names, cfg, out, physics, perturb, _criteria(criterion))
    return 0


def sweep_cmd(
    checkpoint: Path,
    /,
    split_dir: Path,
    radii: str = "1,1.5,2,3,4,6,inf",
    workers: int = 2,
    out: Path = Path("runs/sweep"),
    physics: Literal["eval", "training"] = "eval",
) -> int:
    """Figure 6: Standard MPKPE and OOD SR of a BWM checkpoint against R_safe.

    Args:
        checkpoint: A BWM checkpoint.
        split_dir: Folder written by `bwm eval build-splits`.
        radii: Comma-separated radii; `inf` is the unfiltered limit.
        workers: Processes.
        out: Folder for sweep.json and sweep.png.
        physics: Physics profile of the rollouts.
    """
    values = [float(r) for r in radii.split(",")]
    standard, _ = load_split(split_dir, "standard")
    ood, _ = load_split(split_dir, "ood")
    make_env, _ = es.policy_env_factory(str(checkpoint), es.physics(physics).profile, 0)
    mpkpe, sr = [], []
    for r in values:
        cfg = EvalCfg(r_safe=r, workers=workers)
        make_policy = es.policy_factory(str(checkpoint), r)
        mpkpe.append(
            summarize(evaluate(make_env, make_policy, standard, "standard", cfg))["mpkpe_mm"]
        )
        sr.append(summarize(evaluate(make_env, make_policy, ood, "ood", cfg))["success"])
        label = "inf" if math.isinf(r) else f"{r:g}"
        print(f"R_safe {label:>4}: Standard MPKPE {mpkpe[-1]:7.1f} mm  OOD SR {sr[-1]:5.1f} %")
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(
        json.dumps({"radii": radii.split(","), "standard_mpkpe_mm": mpkpe, "ood_sr": sr}, indent=1)
    )
    print(f"plot: {sweep_plot(values, mpkpe, sr, out / 'sweep.png')}")
    return 0
