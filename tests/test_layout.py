"""Imports point down the floors of docs/layout.md: every import in bricklax/, train.py, eval.py
and benchmarks/ (function-level ones too) names a module on a lower floor or in its own
folder."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
# bottom to top: each folder and its floor; a module's folder is the first its path lies in,
# and train.py and eval.py, at the root, stand on the top floor with benchmarks/
FOLDERS = (
    ("bricklax/sim", 1),
    ("bricklax/expert", 2),
    ("bricklax/reference", 2),
    ("bricklax/learn", 3),
    ("bricklax/evaluation", 4),
    ("bricklax", 0),  # the foundations: config, checkpoint, runtime, cli
    ("benchmarks", 5),
)
ENTRY_POINTS = ("train.py", "eval.py")
TOP = 5


def folder_of(rel: str) -> tuple[str, int]:
    """(folder, floor) of the module file `rel` (a path relative to the repository root)."""
    parent = Path(rel).parent.as_posix()
    for folder, floor in FOLDERS:
        if parent == folder or parent.startswith(f"{folder}/"):
            return folder, floor
    return "", TOP


def module_file(name: str) -> str | None:
    """The repository file of the dotted module `name`; None for a module from elsewhere."""
    path = Path(*name.split("."))
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if (ROOT / candidate).is_file():
            return candidate.as_posix()
    return None


def imported(tree: ast.AST, rel: str):
    """(line, dotted module) of every import in `tree`, the file `rel`'s, relative ones
    resolved; `from package import name` names the submodule where `name` is one."""
    package = Path(rel).parent.parts
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                yield node.lineno, sub if module_file(sub) else base


def sources() -> list[str]:
    files = [*(ROOT / "bricklax").rglob("*.py"), *(ROOT / "benchmarks").rglob("*.py"),
             *(ROOT / name for name in ENTRY_POINTS)]
    return sorted(p.relative_to(ROOT).as_posix() for p in files)


def upward_imports(rel: str, text: str) -> list[str]:
    """The imports of the file `rel` (its text) that point up or sideways, one line each."""
    folder, floor = folder_of(rel)
    found = []
    for line, name in imported(ast.parse(text, rel), rel):
        target = module_file(name)
        if target is None:
            continue  # the standard library or a dependency
        to_folder, to_floor = folder_of(target)
        if to_floor < floor or to_folder == folder:
            continue
        found.append(f"{rel}:{line} imports {name} (floor {to_floor}, {to_folder or '.'}/) "
                     f"from floor {floor} ({folder or '.'}/)")
    return found


def test_every_import_points_down_a_floor():
    found = [line for rel in sources()
             for line in upward_imports(rel, (ROOT / rel).read_text())]
    assert not found, "imports that point up or across a floor:\n" + "\n".join(found)


@pytest.mark.parametrize("rel,text,flagged", [
    ("bricklax/sim/reward.py", "from bricklax.learn import networks\n", True),
    ("bricklax/sim/reward.py", "def f():\n    from bricklax.evaluation import core\n", True),
    ("bricklax/config.py", "from bricklax.sim import cell\n", True),
    ("bricklax/expert/core.py", "from bricklax.reference import pybullet_env\n", True),
    ("bricklax/learn/sac/train.py", "from ..networks import PolicyNetwork\n", False),
    ("bricklax/learn/sac/train.py", "from bricklax.learn import networks\n", False),
    ("bricklax/evaluation/core.py", "from bricklax import cli, config\n", False),
    ("bricklax/sim/env.py", "import numpy as np\nfrom . import cell\n", False),
    ("benchmarks/diagnose/x.py", "from benchmarks import common\nimport train\n", True),
    ("eval.py", "from bricklax.evaluation import core\n", False),
])
def test_the_check_flags_what_points_up(rel, text, flagged):
    assert bool(upward_imports(rel, text)) is flagged
