"""`bwm demo`: the whole pipeline on real sample clips, stage by stage, on the CPU.

1. motion: fetch and import the 21 real G1 clips, with their validation findings;
2. terrain: annotate every clip (paper 3.3), write a picture per clip, check the crawl clip's
   boxes against its ramp mesh; retarget the real human captures (two OMOMO takes, two box
   climbs with their boxes); add procedural step, seat and stair clips with known terrain;
3. train: a few PPO iterations of the BWM and of the MLP baseline (checkpoints kept);
4. evaluate: the four splits in MuJoCo's evaluation physics, a Table 3 for the `hold` and
   `stand` baselines, the teacher and the shipped `pretrained` under three criteria, then a
   live replay and the R_safe sweep plot of Figure 6.

A demo shows the plumbing end to end in minutes; a few iterations do not make a tracker, so
the demo's own checkpoints are a pipeline check and are not evaluated (training that learns:
benchmarks/learn_check.py); Table 3 scores the shipped tracker and the baselines.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from bwm.cli.report import corpus_table
from bwm.motion.corpus import ClipEntry, Corpus, save_corpus
from bwm.motion.samples import fetch_samples


def _crop(corpus: Corpus, out: Path, max_s: float) -> Corpus:
    """Flat clips cut to `max_s` seconds (terrain clips kept whole) so evaluation is quick."""
    from bwm.motion.io import read_motion, write_npz
    from bwm.robots import get_robot
    from bwm.robots.model import RobotModel

    rm = RobotModel.build(get_robot(corpus.robot))
    clips = []
    for c in corpus.clips:
        if c.label not in (None, "flat") or c.duration_s <= max_s:
            clips.append(c)
            continue
        motion = read_motion(corpus.path(c.motion), rm.robot.joint_names)
        short = motion.slice(0, int(max_s * motion.fps) + 1)
        path = out / "clips" / f"{c.name}.npz"
        write_npz(path, short, rm)
        clips.append(
            replace(c, motion=str(path), num_frames=short.num_frames, duration_s=short.duration_s)
        )
    return replace(corpus, clips=tuple(clips))


def _procedural(out: Path, per_kind: int) -> list[ClipEntry]:
    """Step, seat and stair clips made by IK on the G1, with their true terrain."""
    from bwm.motion.io import write_npz
    from bwm.robots import get_robot
    from bwm.robots.model import RobotModel
    from bwm.synth import make_clips
    from bwm.terrain import save_terrain

    rm = RobotModel.build(get_robot("g1"))
    clips = []
    for kind in ("step", "seat", "stairs"):
        for sc in make_clips(kind, per_kind):
            name = f"procedural_{kind}_{sc.seed}"
            write_npz(out / "clips" / f"{name}.npz", sc.motion, rm)
            save_terrain(sc.terrain, out / "clips" / f"{name}.terrain.json")
            clips.append(
                ClipEntry(
                    name=name,
                    motion=str(out / "clips" / f"{name}.npz"),
                    num_frames=sc.motion.num_frames,
                    duration_s=sc.motion.duration_s,
                    terrain=str(out / "clips" / f"{name}.terrain.json"),
                    label=sc.label,
                    source=f"bwm.synth {kind} seed {sc.seed}",
                )
            )
    return clips


def _humans(out: Path, root: Path | None) -> list[ClipEntry]:
    """The real human captures retargeted to the G1: two OMOMO sequences and two box climbs.

    Each OMOMO take is scaled by its subject's listed height; the climbs keep the boxes the
    person climbed as their terrain. Every retarget of a take shares its split group (the
    sample corpus holds holosoma's own retarget of `sub3_largebox_003`).
    """
    from bwm.motion.corpus import load_corpus
    from bwm.retarget.batch import retarget_files
    from bwm.retarget.config import default_config
    from bwm.retarget.samples import fetch_humans

    found = fetch_humans(root)
    folder = out / "humans"
    for name, path in found.omomo.items():
        height = found.omomo_height_m(name)
        retarget_files([path], folder, default_config(), height_m=height, progress=False)
    retarget_files(list(found.climbs.values()), folder, default_config(), progress=False)
    corpus = load_corpus(folder / "manifest.json").absolute()
    return [replace(c, label=c.label or "flat") for c in corpus.clips]


def _train(corpus_path: Path, out: Path, iterations: int, num_envs: int) -> dict[str, Path]:
    from bwm.model.config import bwm_cpu_small
    from bwm.train.config import TrainCfg
    from bwm.train.run import run_training

    checkpoints = {}
    for policy in ("bwm", "mlp"):
        cfg = TrainCfg(
            policy=policy,
            num_envs=num_envs,
            iterations=iterations,
            corpus=corpus_path,
            out_dir=out / policy,
            save_interval=iterations,
            model=bwm_cpu_small(),
        )
        runner, path = run_training(cfg)
        last = runner.history[-1]
        print(
            f"{policy}: {runner.iteration} iterations, tracking reward "
            f"{last.get('reward/tracking', float('nan')):.4f}, checkpoint {path}"
        )
        checkpoints[policy] = path
    return checkpoints


def demo(
    out: Path = Path("runs/demo"),
    root: Path | None = None,
    iterations: int = 4,
    num_envs: int = 16,
    max_clip_s: float = 8.0,
    procedural_per_kind: int = 2,
) -> int:
    """Run the pipeline on the real sample clips and print each stage's results.

    Args:
        out: Folder for everything the demo writes (pictures, checkpoints, tables, plots).
        root: Cache folder of the sample data (default: $BWM_CACHE or ~/.cache/bwm).
        iterations: PPO iterations per policy.
        num_envs: Environments per policy during training.
        max_clip_s: Flat clips are cut to this length for training and evaluation.
        procedural_per_kind: Procedural step, seat and stair clips each.
    """
    from bwm.cli.annotate import annotate_known, annotate_samples
    from bwm.cli.eval import print_split_sizes, run_eval, sweep_cmd
    from bwm.eval.config import EvalCfg
    from bwm.eval.peers.files import fetch_peers
    from bwm.eval.splits import SPLITS, SplitCfg, build_splits, read_meta

    out = out.resolve()
    start = time.perf_counter()

    def stage(title: str) -> None:
        print(f"\n== {title}  [{time.perf_counter() - start:.0f} s]")

    stage("1. motion: the real G1 sample clips")
    samples = fetch_samples(root)
    print(corpus_table(samples))
    stage(f"2. terrain: annotating every clip (pictures in {out / 'terrain'})")
    text, annotated = annotate_samples(samples, out / "terrain")
    print(text)
    stage("2b. real human captures retargeted to the G1 (OMOMO, box climbs)")
    humans = _humans(out, root)
    print(corpus_table(replace(annotated, clips=tuple(humans))))
    print("annotated against the boxes the person climbed (2.5 cm, 5 deg, 5 cm margin):")
    print(annotate_known(replace(annotated, clips=tuple(humans)), out / "humans" / "terrain"))
    corpus = replace(annotated.absolute(), clips=annotated.absolute().clips + tuple(humans))
    corpus = _crop(corpus, out, max_clip_s)
    corpus = replace(corpus, clips=corpus.clips + tuple(_procedural(out, procedural_per_kind)))
    manifest = out / "corpus" / "manifest.json"
    save_corpus(replace(corpus, root=manifest.parent), manifest)
    print(f"demo corpus: {len(corpus.clips)} clips, {corpus.duration_s:.0f} s -> {manifest}")
    split_dir = out / "splits"
    build_splits(replace(corpus, root=manifest.parent), split_dir, SplitCfg(seed=0))
    print_split_sizes(read_meta(split_dir))
    stage(f"3. train: {iterations} iterations each on the training split, CPU")
    ckpts = _train(split_dir / "train" / "manifest.json", out, iterations, num_envs)
    trained = ", ".join(map(str, ckpts.values()))
    print(f"trained checkpoints (a pipeline check, not evaluated): {trained}")
    stage("4. evaluate: the four splits in MuJoCo, evaluation physics (Table 3)")
    fetch_peers(root)
    policies = ["hold", "stand", "holosoma-wbt", "pretrained"]
    run_eval(policies, split_dir, list(SPLITS), EvalCfg(), out / "eval")
    stage("5. watch: the pretrained tracker on a held-out clip")
    _watch(split_dir, out / "video")
    stage("6. the safety radius (Figure 6)")
    sweep_cmd(Path("pretrained"), split_dir=split_dir, radii="1,3,inf", out=out / "sweep")
    stage("done")
    return 0


def _watch(split_dir: Path, out: Path) -> None:
    """`bwm play pretrained` on the first Standard clip, recorded to MP4 and a still PNG."""
    import io
    import sys

    from bwm.cli.play import LiveOptions, play
    from bwm.motion.corpus import load_corpus

    standard = load_corpus(split_dir / "standard" / "manifest.json")
    clip = standard.clips[0]
    stdin, sys.stdin = sys.stdin, io.StringIO("")  # no console R_safe input in the demo
    try:
        play(
            Path("pretrained"),
            motion=standard.path(clip.motion),
            live=LiveOptions(),
            record=out / f"pretrained_{clip.name}.mp4",
            still=out / f"pretrained_{clip.name}.png",
        )
    finally:
        sys.stdin = stdin
