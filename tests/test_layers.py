"""The one-way flow of docs/architecture.md: every import statement of the toolkit (at module level or inside a
function) goes from a room to itself or to a room below it, never up and never sideways."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("dataset", "tracker", "annotator", "eval")

LABELS = ("tracker.project", "tracker.schema", "tracker.replay", "tracker.label", "tracker.review", "tracker.label_dataset")
# room -> the rooms it may import (docs/architecture.md, "Rooms")
MAY_IMPORT = {
    "readers": set(),
    "synth": {"readers"},
    "core": {"readers"},
    "labels": {"core", "readers"},
    "eval": {"readers"},
    "dataset-build": {"labels", "core", "readers"},
    "detector": {"core", "readers"},
    "annotator": {"detector", "eval", "labels", "core", "readers"},
    "bench": {"eval", "detector", "dataset-build", "readers"},
    "cli": {"bench", "annotator", "detector", "dataset-build", "eval", "labels", "core", "synth", "readers"},
}


def room(module: str) -> str:
    last = module.rsplit(".", 1)[-1]
    if "cli" in last or last == "commands":
        return "cli"
    for prefix, name in (("dataset.synth", "synth"), ("dataset.build", "dataset-build"), ("dataset", "readers"),
                         ("tracker.detector", "detector"), *((m, "labels") for m in LABELS), ("tracker", "core"),
                         ("annotator", "annotator"), ("eval.bench", "bench"), ("eval", "eval")):
        if module == prefix or module.startswith(prefix + "."):
            return name
    raise AssertionError(f"{module}: in no room")


def _modules(root: Path):
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            name = ".".join(f.relative_to(root).with_suffix("").parts)
            yield name.removesuffix(".__init__"), f


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module


def violations(root: Path) -> tuple[list[str], set[str]]:
    """Imports of the tree at ``root`` that break :data:`MAY_IMPORT`, and the rooms its modules fill."""
    bad, seen = [], set()
    for name, path in _modules(root):
        src = room(name)
        seen.add(src)
        for line, target in _imports(path):
            if target.split(".")[0] not in PACKAGES:
                continue
            dst = room(target)
            if dst != src and dst not in MAY_IMPORT[src]:
                bad.append(f"{name}:{line} ({src}) imports {target} ({dst})")
    return bad, seen


def test_imports_flow_one_way():
    bad, seen = violations(REPO)
    assert bad == []
    assert seen == set(MAY_IMPORT)  # every room of the table holds modules, so no rule is vacuous


def test_an_upward_or_sideways_import_is_found(tmp_path):
    files = {
        "tracker/blobs.py": "import numpy as np\nfrom dataset.events import Events\n",
        "tracker/label.py": "def f():\n    from dataset.commands import scan\n",
        "eval/api.py": "from eval.bench import runner\n",
        "tracker/detector/api.py": "from tracker.project import load_project\n",
        "annotator/model.py": "from tracker.replay import SeededRun\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    bad, _ = violations(tmp_path)
    assert sorted(bad) == ["eval.api:1 (eval) imports eval.bench (bench)",
                   "tracker.detector.api:1 (detector) imports tracker.project (labels)",
                   "tracker.label:2 (labels) imports dataset.commands (cli)"]
