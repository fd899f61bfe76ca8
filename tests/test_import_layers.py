"""The packages' import rules (docs/design.md "Layers"), checked on the source itself.

Every ``import`` counts, the ones inside functions too: a lazy import is still a
dependency. The rules follow the data flow acquisition -> labelling_app -> augment ->
dataset -> trainer, with the shared types and formats in ``dataset``:

* the shared core of ``dataset`` imports no other graspkit package;
* ``acquisition``, ``labelling_app`` and ``augment`` import themselves and that core only
  (they never import each other, the trainer or the CLI);
* the dataset build (``dataset.build``, ``dataset.samples``) may run ``augment`` too;
* ``dataset.trainer`` imports ``dataset`` only, and only ``graspkit`` imports the trainer;
* ``graspkit`` (the CLI and the demo) may import everything; nothing imports ``graspkit``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("acquisition", "labelling_app", "augment", "dataset", "graspkit")
BUILD = ("dataset.build", "dataset.samples")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in ``path``, relative ones resolved."""
    mod = _module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            # ``from dataset import trainer`` imports the subpackage
            out += [(node.lineno, f"{name}.{a.name}") for a in node.names
                    if (ROOT / Path(*name.split("."), a.name)).exists()]
    return out


def layer(module: str) -> str | None:
    top = module.split(".")[0]
    if top not in PACKAGES:
        return None
    if module == "dataset.trainer" or module.startswith("dataset.trainer."):
        return "trainer"
    if top == "dataset":
        return "build" if module in BUILD else "dataset"
    return top


ALLOWED = {
    "dataset": {"dataset"},
    "acquisition": {"acquisition", "dataset"},
    "labelling_app": {"labelling_app", "dataset"},
    "augment": {"augment", "dataset"},
    "build": {"build", "dataset", "augment"},
    "trainer": {"trainer", "dataset"},
    "graspkit": {"graspkit", "acquisition", "labelling_app", "augment", "dataset", "build", "trainer"},
}


def violations() -> list[str]:
    bad = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mod = _module_name(path)
            src = layer(mod)
            for line, target in imports_of(path):
                dst = layer(target)
                if dst is not None and dst not in ALLOWED[src]:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: {mod} ({src}) imports {target} ({dst})")
    return bad


def test_every_import_follows_the_layers():
    bad = violations()
    assert not bad, "imports against the layers (docs/design.md 'Layers'):\n" + "\n".join(bad)


@pytest.mark.parametrize(("source", "text", "ok"), [
    ("augment/x.py", "from acquisition.sim.world import make_world", False),
    ("dataset/x.py", "def f():\n    from graspkit import __version__", False),
    ("dataset/x.py", "from .trainer import train", False),
    ("dataset/trainer/x.py", "from ..folder import open_info", True),
    ("dataset/trainer/x.py", "from labelling_app import db", False),
    ("acquisition/x.py", "from dataset.trial_files import EVENTS", True),
])
def test_the_checker_sees_what_it_should(source, text, ok, tmp_path):
    """The rule check itself can fail: planted imports are caught (or let through)."""
    path = tmp_path / source
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        src = layer(_module_name(path))
        found = [t for _, t in imports_of(path)]
        flagged = [t for t in found if layer(t) is not None and layer(t) not in ALLOWED[src]]
    finally:
        ROOT = saved
    assert bool(flagged) != ok, (source, text, found)
