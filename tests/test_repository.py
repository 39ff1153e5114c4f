"""The repository's own rules: import floors, no pointers outside it, a map that is true.

The allowed order of `src/bwm`'s packages is written once here and once in
`docs/architecture.md` (a test checks that the two agree).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "bwm"
ARCHITECTURE = ROOT / "docs" / "architecture.md"

FLOORS: tuple[tuple[str, ...], ...] = (
    ("errors", "atomic", "openmp", "report", "parallel"),
    ("state", "tmath", "observations"),
    ("robots",),
    ("motion",),
    ("terrain",),
    ("synth",),
    ("sim",),
    ("retarget",),
    ("model",),
    ("filter",),
    ("controller",),
    ("checkpoint", "run_config", "pretrained"),
    ("eval",),
    ("env",),
    ("train",),
    ("deploy",),
    ("cli", "__main__"),
)
"""Bottom-up: a package may import packages of lower floors only. Within the first and the
contract floors, modules may import each other in the order listed."""

NEVER = {"deploy": ("env", "train"), "eval": ("env", "train")}
"""Deployment and evaluation reach the training MDP only through the shared contract floor."""


def _rank() -> dict[str, tuple[int, int]]:
    return {name: (i, j) for i, floor in enumerate(FLOORS) for j, name in enumerate(floor)}


def _package(f: Path) -> str:
    rel = f.relative_to(SRC).parts
    return "bwm" if rel == ("__init__.py",) else rel[0].removesuffix(".py")


def import_edges(src: Path = SRC) -> set[tuple[str, str, str]]:
    """(importer package, imported package, file) for every absolute `bwm.` import."""
    edges = set()
    for f in sorted(src.rglob("*.py")):
        a = _package(f)
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                mods = [n.name for n in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods = [node.module or ""]
            else:
                continue
            for m in mods:
                parts = m.split(".")
                if parts[0] == "bwm" and len(parts) > 1 and parts[1] != a:
                    edges.add((a, parts[1], str(f.relative_to(ROOT))))
    return edges


def floor_violations(edges: set[tuple[str, str, str]]) -> list[str]:
    """Every edge that points up the order, sideways on a floor out of order, or is banned."""
    rank, bad = _rank(), []
    for a, b, where in sorted(edges):
        if a == "bwm":
            continue  # the package's own __init__ may re-export anything
        if a not in rank or b not in rank:
            bad.append(f"{where}: {a} -> {b}: package not placed on a floor (add it to FLOORS)")
        elif rank[b] >= rank[a]:
            bad.append(f"{where}: {a} -> {b} imports upward")
        elif b in NEVER.get(a, ()):
            bad.append(f"{where}: {a} -> {b} is banned")
    return bad


def test_every_package_sits_on_a_floor_and_imports_only_downward() -> None:
    assert floor_violations(import_edges()) == []


def test_no_cycle_between_packages() -> None:
    pairs = {(a, b) for a, b, _ in import_edges()}
    assert sorted((a, b) for a, b in pairs if (b, a) in pairs and a < b) == []


def test_floor_check_catches_upward_banned_and_unknown_edges() -> None:
    edges = {
        ("motion", "env", "x.py"),
        ("eval", "env", "y.py"),
        ("deploy", "train", "z.py"),
        ("newthing", "motion", "w.py"),
        ("env", "motion", "ok.py"),
    }
    found = floor_violations(edges)
    assert len(found) == 4 and not any("ok.py" in f for f in found)


def test_every_package_of_src_is_on_a_floor() -> None:
    names = {p.name.removesuffix(".py") for p in SRC.iterdir() if not p.name.startswith("_")}
    names |= {"__main__"}
    placed = {n for floor in FLOORS for n in floor}
    assert sorted(n for n in names if n not in placed and n != "py.typed") == []


OUTSIDE = re.compile(
    r"\.\./shared|notes/(building|anchors|style|peer)|\bissue [0-9]+|/wo[r]k/|/ro[o]t/"
)
"""Pointers a person who clones the repository cannot follow."""


def _tracked_text_files() -> list[Path]:
    out = [ROOT / "README.md"]
    for d in ("src", "tests", "benchmarks", "docs"):
        for f in (ROOT / d).rglob("*"):
            skip = ".egg-info" in str(f) or "__pycache__" in f.parts
            if f.is_file() and not skip and f.suffix in {".py", ".md", ".sh", ".toml", ".txt"}:
                out.append(f)
    return out


def test_nothing_points_outside_the_repository() -> None:
    hits = []
    for f in _tracked_text_files():
        for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()[:80]}")
    assert hits == []


def test_outside_pattern_matches_what_it_must() -> None:
    # Built from pieces so that this file itself holds no such pointer.
    pointers = (
        "../" + "shared/x",
        "notes/" + "anchors.md",
        "(iss" + "ue 7)",
        "/wo" + "rk/x",
        "/ro" + "ot/x",
    )
    for s in pointers:
        assert OUTSIDE.search(s), s
    for s in ("tissue 7", "issues", "shared memory"):
        assert not OUTSIDE.search(s), s


def test_architecture_is_linked_from_the_readme() -> None:
    assert "docs/architecture.md" in (ROOT / "README.md").read_text()


def test_every_path_the_architecture_names_exists() -> None:
    text = ARCHITECTURE.read_text()
    paths = set(re.findall(r"`((?:src|tests|benchmarks|docs)/[\w/.\-]+)`", text))
    paths |= {f"src/bwm/{p}" for p in re.findall(r"`bwm/([\w/.\-]+\.py)`", text)}
    assert len(paths) > 20
    assert sorted(p for p in paths if not (ROOT / p.split(":")[0]).exists()) == []


def test_architecture_states_the_same_floors() -> None:
    text = ARCHITECTURE.read_text()
    block = text.split("<!-- floors -->")[1]
    rows = [r for r in block.splitlines() if r.startswith("| ") and r[2].isdigit()]
    doc = tuple(tuple(x.strip(" `") for x in r.split("|")[2].split(",")) for r in rows)
    assert doc == FLOORS


@pytest.mark.parametrize("pkg", ["deploy", "eval"])
def test_deploy_and_eval_reach_no_training_package(pkg: str) -> None:
    assert [e for e in import_edges() if e[0] == pkg and e[1] in ("env", "train")] == []
