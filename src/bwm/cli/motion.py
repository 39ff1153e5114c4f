"""`bwm motion ...`: inspect, convert and import motion files."""

from __future__ import annotations

from pathlib import Path

from bwm.cli.report import CLIP_COLUMNS, clip_row
from bwm.errors import BwmInputError
from bwm.motion.augment import mirror, time_scaled
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.motion.io import read_motion, write_motion
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.validate import findings
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel


def info(files: list[Path], /, robot: str = "g1", csv_fps: float = 30.0) -> int:
    """Print duration, frame rate, ranges and validation findings of motion files.

    An unreadable file is reported in one line and the others are still summarised; the exit
    code is then 2.

    Args:
        files: Motion files (.npz, .csv, .pkl).
        robot: Robot the motions are retargeted to.
        csv_fps: Frame rate of .csv files (the LAFAN1-G1 convention is 30).
    """
    rm = RobotModel.build(get_robot(robot))
    rows, notes, failed = [], [], 0
    for path in files:
        try:
            motion = read_motion(path, rm.robot.joint_names, fps=None, csv_fps=csv_fps)
        except BwmInputError as exc:
            failed += 1
            notes.append(f"{path}: unreadable: {exc.problem}. Fix: {exc.fix}")
            continue
        rows.append(clip_row(rm, motion))
        notes += [
            f"{motion.name}: {line}"
            for line in findings(rm, motion, forward_kinematics(rm, motion)).lines()
        ]
    print(markdown_table(CLIP_COLUMNS, rows))
    print("\n".join(notes))
    return 2 if failed else 0


def convert(
    src: Path, dst: Path, /, robot: str = "g1", fps: float | None = None, csv_fps: float = 30.0
) -> int:
    """Convert a motion between .npz (bwm/BeyondMimic), .csv (LAFAN1-G1) and .pkl (GMR).

    Args:
        src: Input motion file.
        dst: Output file; its suffix picks the format.
        robot: Robot the motion is retargeted to.
        fps: Resample to this rate (default: keep the input's; .csv output is usually 30).
        csv_fps: Frame rate of a .csv input.
    """
    rm = RobotModel.build(get_robot(robot))
    motion = read_motion(src, rm.robot.joint_names, fps=fps, csv_fps=csv_fps)
    write_motion(dst, motion, rm)
    print(f"{src} -> {dst}: {motion.num_frames} frames at {motion.fps:g} Hz")
    return 0


def import_(files: list[Path], /, out: Path, robot: str = "g1", csv_fps: float = 30.0) -> int:
    """Import motion files into a corpus folder (50 Hz bwm .npz plus manifest.json).

    One unreadable file is reported and skipped; the others are imported.

    Args:
        files: Motion files in any supported format.
        out: Corpus folder; an existing manifest there is extended.
        robot: Robot the motions are retargeted to.
        csv_fps: Frame rate of .csv inputs.
    """
    rm = RobotModel.build(get_robot(robot))
    manifest = out / "manifest.json"
    corpus = (
        load_corpus(manifest) if manifest.is_file() else Corpus(root=out, robot=robot, clips=())
    )
    failed = 0
    for path in files:
        try:
            motion = read_motion(path, rm.robot.joint_names, csv_fps=csv_fps)
        except BwmInputError as exc:
            failed += 1
            print(f"skipped {exc}")
            continue
        write_motion(out / f"{motion.name}.npz", motion, rm)
        corpus = corpus.with_clip(
            ClipEntry(
                name=motion.name,
                motion=f"{motion.name}.npz",
                num_frames=motion.num_frames,
                duration_s=motion.duration_s,
                source=str(path),
            )
        )
    save_corpus(corpus, manifest)
    print(f"{len(files) - failed} of {len(files)} imported into {manifest}")
    return 1 if failed else 0


def augment(
    manifest: Path,
    /,
    out: Path,
    mirror_clips: bool = True,
    speeds: tuple[float, ...] = (),
    speed_match: tuple[str, ...] = (),
) -> int:
    """Write a corpus of the clips of `manifest` plus their mirror images and time-scaled copies.

    Flat clips without terrain get a left-right mirror image (`bwm.motion.augment.mirror`) and,
    where their name contains one of `speed_match` (every clip if none is given), a copy played
    at each of `speeds` (and its mirror image). Clips with terrain are kept as they are, not
    augmented. The new manifest lists the original clips first (absolute paths), then the new
    ones, in the order of the originals; one unreadable clip is reported and skipped. Every new
    clip gets the group of its original (its group, or its name when it has none), so a split
    keeps them on one side.

    Args:
        manifest: Corpus manifest to augment (it is not changed).
        out: Folder for the new clips (`clips/`) and `manifest.json`.
        mirror_clips: Add each clip's mirror image.
        speeds: Playback speeds of the time-scaled copies (e.g. 0.75 1.5).
        speed_match: Name substrings of the clips that get time-scaled copies.
    """
    corpus = load_corpus(manifest).absolute()
    rm = RobotModel.build(get_robot(corpus.robot))
    new, failed = [], 0
    for clip in corpus.clips:
        if clip.label not in (None, "flat") or clip.terrain:
            continue
        try:
            motion = read_motion(corpus.path(clip.motion), rm.robot.joint_names)
        except BwmInputError as exc:
            failed += 1
            print(f"skipped {exc}")
            continue
        variants = [mirror(motion)] if mirror_clips else []
        if not speed_match or any(part in clip.name for part in speed_match):
            for speed in speeds:
                scaled = time_scaled(motion, speed)
                variants += [scaled, mirror(scaled)] if mirror_clips else [scaled]
        for v in variants:
            path = out / "clips" / f"{v.name}.npz"
            write_motion(path, v, rm)
            how = v.meta.get("augmented", "") + (
                f" x{v.meta['speed']:g}" if "speed" in v.meta else ""
            )
            new.append(
                ClipEntry(
                    name=v.name, motion=str(path), num_frames=v.num_frames,
                    duration_s=v.duration_s, label=clip.label,
                    source=f"{clip.source} ({how.strip()})", group=clip.group_key,
                )
            )  # fmt: skip
    save_corpus(
        Corpus(root=out, robot=corpus.robot, clips=corpus.clips + tuple(new)), out / "manifest.json"
    )
    print(f"{len(corpus.clips)} clips + {len(new)} new -> {out / 'manifest.json'}")
    return 1 if failed else 0
