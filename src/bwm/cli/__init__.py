"""The `bwm` command: one explicit table of subcommands, each parsed by tyro.

Subcommands may be two words (`bwm motion info`). Each entry names a module and a function
that is imported only when that subcommand runs, so `bwm --help` stays fast and the deployment
commands never import the training stack. A function marked `parses_own_args = True` is called
with the raw arguments and its prog name instead (`bwm train`, whose `--preset` chooses the
defaults tyro then shows and overrides).
"""

from __future__ import annotations

import importlib
import sys

from bwm.errors import BwmInputError
from bwm.openmp import limit_openmp_spin

COMMANDS: dict[str, tuple[str, str, str]] = {}
"""Subcommand -> (module, function, one-line help)."""


def register_command(name: str, module: str, function: str, help_text: str) -> None:
    """Add a subcommand; names are unique."""
    if name in COMMANDS:
        raise ValueError(f"command {name!r} is already registered")
    COMMANDS[name] = (module, function, help_text)


register_command("demo", "bwm.cli.demo", "demo", "Run the whole pipeline on the sample data.")
register_command(
    "data samples", "bwm.cli.data", "samples", "Fetch and import the real sample clips."
)
register_command(
    "data peers", "bwm.cli.data", "peers", "Fetch the released peer policies (holosoma ONNX)."
)
register_command(
    "data humans", "bwm.cli.data", "humans", "Fetch the real human captures (OMOMO, climbs)."
)
register_command("motion info", "bwm.cli.motion", "info", "Summarise and validate motion files.")
register_command("motion convert", "bwm.cli.motion", "convert", "Convert a motion file.")
register_command("train", "bwm.cli.train", "train", "Train a policy with sequence-level PPO.")
register_command(
    "distill", "bwm.cli.distill", "distill", "Distil teacher policies into a student (DAgger)."
)
register_command(
    "expert train", "bwm.cli.expert", "expert_train", "Train the privileged expert with PPO."
)
register_command(
    "expert split", "bwm.cli.expert", "expert_split", "Carve the expert's validation clips."
)
register_command("export", "bwm.cli.export", "export", "Export the deployed step to ONNX.")
register_command("eval", "bwm.cli.eval", "eval_cmd", "Score checkpoints on the four splits.")
register_command(
    "eval build-splits", "bwm.cli.eval", "build_splits_cmd", "Write the split manifests."
)
register_command("sweep", "bwm.cli.eval", "sweep_cmd", "Sweep the safety radius (Figure 6).")
register_command("play", "bwm.cli.play", "play", "Run the policy live at 50 Hz on a motion file.")
register_command("serve", "bwm.cli.play", "serve", "Drive the policy from a WebSocket stream.")
register_command(
    "deploy", "bwm.cli.deploy", "deploy", "Run the policy on a G1 over Unitree SDK2 DDS."
)
register_command(
    "sim-bridge", "bwm.cli.deploy", "sim_bridge", "Simulate a G1 on the Unitree SDK2 DDS topics."
)
register_command("motion import", "bwm.cli.motion", "import_", "Import motion files into a corpus.")
register_command(
    "motion augment", "bwm.cli.motion", "augment", "Add mirrored and time-scaled clips to a corpus."
)
register_command(
    "checkpoint upgrade", "bwm.cli.checkpoint", "upgrade", "Convert an old pickled checkpoint."
)
register_command("annotate", "bwm.cli.annotate", "annotate", "Annotate clips with terrain boxes.")
register_command("retarget", "bwm.cli.retarget", "retarget", "Retarget human motion to the G1.")


def _usage() -> str:
    width = max(len(n) for n in COMMANDS)
    rows = "\n".join(f"  bwm {n:<{width}}  {h}" for n, (_, _, h) in COMMANDS.items())
    return f"usage: bwm COMMAND [--help]\n\ncommands:\n{rows}\n"


def _resolve(argv: list[str]) -> tuple[str, list[str]] | None:
    for words in (2, 1):
        name = " ".join(argv[:words])
        if len(argv) >= words and name in COMMANDS:
            return name, argv[words:]
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `bwm` script."""
    limit_openmp_spin()  # before any subcommand imports torch
    import tyro

    argv = sys.argv[1:] if argv is None else argv
    found = _resolve(argv)
    if found is None:
        sys.stdout.write(_usage())
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    name, rest = found
    module, function, _ = COMMANDS[name]
    fn = getattr(importlib.import_module(module), function)
    try:
        if getattr(fn, "parses_own_args", False):
            result = fn(rest, f"bwm {name}")
        else:
            result = tyro.cli(fn, args=rest, prog=f"bwm {name}")
    except BwmInputError as exc:
        sys.stderr.write(f"bwm {name}: error: {exc}\n")
        return 2
    return int(result or 0)
