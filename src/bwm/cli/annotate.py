"""`bwm annotate`: recover the boxes each clip was performed on (paper 3.3)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np

from bwm.errors import BwmInputError
from bwm.motion.corpus import Corpus, load_corpus
from bwm.terrain.annotate import AnnotateCfg
from bwm.terrain.corpus_run import ClipJob, run_jobs, summary, update_manifest


def _jobs(inputs: list[Path], out: Path, plot: bool) -> tuple[list[ClipJob], list]:
    jobs, corpora = [], []
    for path in inputs:
        if path.suffix == ".json":
            corpus = load_corpus(path)
            corpora.append((corpus, path))
            for c in corpus.clips:
                known = c.terrain if c.terrain and c.terrain.endswith(".json") else None
                truth = corpus.path(known) if known else None
                jobs.append(_job(c.name, corpus.path(c.motion), out, plot, truth))
        elif path.is_file():
            jobs.append(_job(path.stem, path, out, plot))
        else:
            raise BwmInputError(path, "no such motion file or manifest", "check the path")
    return jobs, corpora


def _job(name: str, motion: Path, out: Path, plot: bool, truth: Path | None = None) -> ClipJob:
    return ClipJob(
        name,
        str(motion),
        str(out / f"{name}.terrain.json"),
        str(out / f"{name}.png") if plot else None,
        str(truth) if plot and truth is not None else None,
    )


def annotate(
    inputs: list[Path],
    /,
    out: Path,
    contact_links: tuple[str, ...] = (),
    workers: int = 1,
    backend: Literal["local", "ray"] = "local",
    plot: bool = False,
    robot: str = "g1",
) -> int:
    """Annotate motion files or whole corpora with terrain boxes.

    Args:
        inputs: Motion files (.npz, .csv, .pkl) or corpus manifests (manifest.json).
        out: Folder for the terrain JSON files (and pictures).
        contact_links: Links to sample (default: the robot's two ankle links).
        workers: Parallel workers.
        backend: A local process pool, or the same per-clip function on a Ray cluster
            (`RAY_ADDRESS`; local Ray when unset; needs the `ray` extra).
        plot: Also write one PNG per clip (top and side views of contacts and boxes) and a
            3D picture of the robot on its boxes at a few contact frames (`<clip>_3d.png`).
        robot: Robot the motions are retargeted to.
    """
    if not inputs:
        raise BwmInputError("bwm annotate", "no input given", "name motion files or a manifest")
    jobs, corpora = _jobs(inputs, out, plot)
    outcomes = run_jobs(
        jobs,
        AnnotateCfg(contact_links=tuple(contact_links)),
        robot=robot,
        workers=workers,
        backend=backend,
    )
    for corpus, manifest in corpora:
        names = {c.name for c in corpus.clips}
        update_manifest(corpus, [o for o in outcomes if o.name in names], manifest)
    if plot:
        _render_all(jobs, outcomes, robot)
    print(summary(outcomes))
    return 1 if any(o.status in ("failed", "overflow") for o in outcomes) else 0


STILLS = 4
"""Frames in the 3D picture of a clip."""


def _render_all(jobs: list[ClipJob], outcomes, robot: str) -> None:
    """A 3D picture per annotated clip next to its PNG (`<clip>_3d.png`), when GL is here."""
    from bwm.deploy.render import RenderError

    by_name = {j.name: j for j in jobs}
    for o in outcomes:
        if o.status == "failed":
            continue
        job = by_name[o.name]
        try:
            render_stills(job.motion_path, job.out_path, _stills_path(job), robot)
        except RenderError as exc:
            print(f"(no 3D pictures: {exc})")
            return


def _stills_path(job: ClipJob) -> Path:
    assert job.plot_path is not None, "only jobs with a plot have 3-D stills"
    return Path(job.plot_path).with_name(Path(job.plot_path).stem + "_3d.png")


def render_stills(
    motion_path: str | Path, terrain_path: str | Path, out: Path, robot: str = "g1"
) -> Path:
    """The annotated scene rendered offscreen at a few contact frames, side by side, as PNG.

    Raises:
        RenderError: Without an offscreen OpenGL context (the message names the fix).
    """
    import imageio.v2 as imageio
    import mujoco

    from bwm.atomic import atomic_write
    from bwm.deploy.render import RenderError, select_gl_backend
    from bwm.motion.io import read_motion
    from bwm.robots import get_robot
    from bwm.robots.model import RobotModel
    from bwm.terrain import load_terrain
    from bwm.terrain.scene3d import contact_frames, scene_model, scene_qpos

    rm = RobotModel.build(get_robot(robot))
    motion = read_motion(motion_path, rm.robot.joint_names, fps=50.0)
    terrain = load_terrain(terrain_path)
    model = scene_model(rm, terrain)
    frames = contact_frames(rm, motion, terrain, STILLS)
    select_gl_backend()
    width, height = 480, 400
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # MuJoCo raises plain errors for a missing GL context.
        raise RenderError(f"no offscreen OpenGL context ({exc})") from None
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation = 3.0, -20.0
    images = []
    try:
        for q in scene_qpos(rm, model, motion, frames):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            cam.lookat[:] = [q[0], q[1], q[2] - 0.25]
            cam.azimuth = 135.0
            renderer.update_scene(data, cam)
            images.append(renderer.render())
    finally:
        renderer.close()
    atomic_write(out, lambda p: imageio.imwrite(p, np.concatenate(images, axis=1), format="png"))
    return out


CLIMB_TOLERANCES = {"height_m": 0.025, "orientation_deg": 5.0, "footprint_margin_m": 0.05}
"""How a recovered box must match a real one: top height, normal, footprint margin."""


def annotate_known(corpus: Corpus, out_dir: Path) -> str:
    """Annotate the clips of `corpus` whose terrain is known boxes, and score them (`bwm demo`).

    Writes terrain JSON and a picture per clip (the real boxes drawn beside the recovered ones)
    under `out_dir`; the manifest is not changed. Returns one line per clip: real boxes
    recovered (`CLIMB_TOLERANCES`) and spurious boxes.
    """
    from bwm.terrain import load_terrain
    from bwm.terrain.audit import AuditTolerances, audit
    from bwm.terrain.corpus_run import known_boxes

    clips = [c for c in corpus.clips if known_boxes(corpus, c.name)]
    assert all(c.terrain for c in clips)  # known boxes are a terrain file
    jobs = [
        _job(c.name, corpus.path(c.motion), out_dir, True, corpus.path(str(c.terrain)))
        for c in clips
    ]
    run_jobs(jobs, AnnotateCfg(), progress=False)
    lines = []
    for c, job in zip(clips, jobs, strict=True):
        truth = load_terrain(corpus.path(str(c.terrain)))
        result = audit(load_terrain(job.out_path), truth, AuditTolerances(**CLIMB_TOLERANCES))
        found = sum(s.found for s in result.supports)
        lines.append(
            f"{c.name}: {found} of {len(truth.boxes)} real boxes recovered, "
            f"{len(result.spurious)} spurious (picture {job.plot_path})"
        )
    return "\n".join(lines)


def annotate_samples(corpus: Corpus, out_dir: Path) -> tuple[str, Corpus]:
    """Annotate the sample clips with pictures (for `bwm demo`).

    Writes terrain JSON and PNGs under `out_dir` and an annotated copy of the corpus manifest
    (`out_dir/manifest.json`, motions referenced where they are); the samples' own manifest is
    not changed. Clips whose corpus terrain is a mesh are also annotated with every contact
    link and their boxes measured against the mesh per link, which shows model mismatches: the
    crawl clip was retargeted on a G1 with shorter hands than this model's capsules, so its
    hands sink into the ramp and the boxes under them sit low.

    Returns:
        A printable summary, and the annotated corpus.
    """
    out_dir = Path(out_dir)
    jobs = [_job(c.name, corpus.path(c.motion), out_dir, True) for c in corpus.clips]
    outcomes = run_jobs(jobs, AnnotateCfg(), progress=False)
    lines = [summary(outcomes)]
    for entry in corpus.clips:
        if entry.terrain and entry.terrain.endswith(".obj"):
            lines.append(mesh_check(corpus, entry))
    absolute = Corpus(
        root=out_dir,
        robot=corpus.robot,
        clips=tuple(
            replace(c, motion=str(corpus.path(c.motion)), terrain=None) for c in corpus.clips
        ),
    )
    annotated = update_manifest(absolute, outcomes, out_dir / "manifest.json")
    return "\n".join(lines), annotated


def mesh_check(corpus: Corpus, entry) -> str:
    """Per-link height and angle of a clip's boxes against its mesh, for ankles and all links."""
    from bwm.motion.io import read_motion
    from bwm.report import markdown_table
    from bwm.robots import get_robot
    from bwm.robots.model import RobotModel
    from bwm.terrain.annotate import annotate as run
    from bwm.terrain.mesh import box_vs_mesh, read_obj

    rm = RobotModel.build(get_robot(corpus.robot))
    motion = read_motion(corpus.path(entry.motion), rm.robot.joint_names)
    mesh = read_obj(corpus.path(entry.terrain))
    rows = []
    for name, links in (
        ("ankles", rm.robot.contact_links_default),
        ("all links", rm.robot.contact_links_all),
    ):
        result = run(rm, motion, AnnotateCfg(contact_links=links))
        per_link: dict[str, list[tuple[float, float]]] = {}
        for box, box_links in zip(result.terrain.boxes, result.box_links, strict=True):
            for link in box_links:
                per_link.setdefault(link, []).append(box_vs_mesh(box, mesh))
        for link, errs in sorted(per_link.items()):
            dz, ang = np.array(errs).T
            rows.append(
                [
                    name,
                    link,
                    len(errs),
                    f"{100 * np.median(dz):+.1f}",
                    f"{100 * dz.min():+.1f}",
                    f"{np.median(ang):.1f}",
                ]
            )
    table = markdown_table(
        ["links", "link", "boxes", "median top - mesh (cm)", "lowest (cm)", "median angle (deg)"],
        rows,
    )
    return (
        f"\n{entry.name} against {entry.terrain}:\n{table}\n"
        "Boxes made by the hands sit low: this clip was retargeted on a G1 whose hands are "
        "shorter than this model's capsules, so on this model its hands sink into the ramp."
    )
