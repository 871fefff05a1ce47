"""The package's import rules (docs/architecture.md), checked on the source's own imports.

Each rule names the autolabel packages a module may import; a module-level import and one
inside a function count alike (a lazy import is still a dependency). Every rule is shown to
fire on a made-up module that breaks it, so the test cannot pass by checking nothing.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "autolabel"

BASE = {"errors", "_version", "atomic", "png", "transform"}
"""Rule 1: the modules everything may use; they import nothing of autolabel but errors."""
CONFIG = BASE | {"geo", "rig"}
"""The WGS84 <-> local frame and the rig file: they import only BASE."""


def _stage_modules() -> set[str]:
    """Return the modules (or packages) of stages/ that are stages, read from the tree.

    A stage names itself with a top-level `STAGE = "..."` (in its module, or in a module of its
    package), or is one of the stages the manifest records; the rest (runtime, sampling,
    pipeline, options, video ...) are shared by them or drive them.
    """
    from autolabel.dataset.manifest import STAGES

    root = PACKAGE / "stages"
    found = set()
    for path in root.rglob("*.py"):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            if any(isinstance(t, ast.Name) and t.id == "STAGE" for t in targets):
                found.add(path.relative_to(root).parts[0].removesuffix(".py"))
    return found | {s for s in STAGES if (root / f"{s}.py").is_file() or (root / s).is_dir()}


STAGE_MODULES = _stage_modules()

ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "_version": set(),
    "atomic": {"errors"},
    "png": {"errors"},
    "transform": {"errors"},
    "geo": BASE,
    "rig": BASE,
    "camera": BASE | {"camera"},
    "dataset": BASE | {"dataset"},
    "recording": CONFIG | {"recording", "sync"},
    "sync": CONFIG | {"recording", "sync"},
    "field": CONFIG | {"camera", "field"},
    "label": CONFIG | {"camera", "field", "label"},
    "bagwriter": CONFIG | {"bagwriter", "recording"},
    "evaluate": CONFIG
    | {"camera", "field", "label", "dataset", "evaluate", "stages.runtime", "stages.scene"},
    "refine": CONFIG | {"camera", "field", "label", "refine"},
    "stages": CONFIG
    | {"camera", "dataset", "recording", "sync", "field", "label", "refine", "stages"},
    "synth": CONFIG
    | {"camera", "dataset", "recording", "sync", "field", "label", "bagwriter", "synth"},
    "export": CONFIG
    | {"camera", "dataset", "field", "label", "export", "stages.runtime", "stages.scene"},
}
"""What each top-level module or package may import (its first name under autolabel)."""

SYNTH_MAY_DRIVE = {"stages.pipeline", "stages.options"}
"""Rule 6: the demo runs the pipeline; nothing else in synth/ may use a stage."""


def _imports(tree: ast.AST, module: str) -> list[str]:
    """Return the autolabel modules `tree` imports, as dotted names under autolabel."""
    parts = module.split(".")
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.split(".")[0] == "autolabel"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the importing module's package
                base = parts[: len(parts) - node.level]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] == "autolabel":
                out.append(name)
                out += [f"{name}.{a.name}" for a in node.names]  # `from autolabel import x`
    return [name.split(".", 1)[1] for name in out if "." in name]


def _existing(name: str) -> str | None:
    """Return the longest prefix of `name` that is a module or package of autolabel."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        path = PACKAGE.joinpath(*parts[:n])
        if path.with_suffix(".py").is_file() or (path / "__init__.py").is_file():
            return ".".join(parts[:n])
    return None


def violations(module: str, source: str) -> list[str]:
    """Return the import rules `source`, the text of autolabel.`module`, breaks."""
    tree = ast.parse(source)
    if module in ("", "__init__"):
        return [f"{module or '__init__'} imports the CLI" for n in _imports(tree, "autolabel")
                if n.startswith("cli")]  # fmt: skip
    top = module.split(".")[0]
    out: list[str] = []
    for name in _imports(tree, f"autolabel.{module}"):
        target = _existing(name) or name
        first = target.split(".")[0]
        if top in ("cli", "__main__"):
            continue
        if first == "cli":
            out.append(f"{module} imports {target}: nothing imports the CLI")
            continue
        if top == "synth" and target in SYNTH_MAY_DRIVE and module == "synth.demo":
            continue
        allowed = ALLOWED.get(top)
        if allowed is None:
            out.append(f"{module}: no import rule for the package {top!r}; add one")
            break
        if first not in allowed and ".".join(target.split(".")[:2]) not in allowed:
            out.append(f"{module} imports {target}: {top} may import only {sorted(allowed)}")
            continue
        # Rule 5: one stage never imports another stage's module.
        if top == "stages" and first == "stages":
            mine = module.split(".")[1] if "." in module else ""
            theirs = target.split(".")[1] if "." in target else ""
            if theirs in STAGE_MODULES and theirs != mine and mine in STAGE_MODULES:
                out.append(
                    f"{module} imports {target}: a stage uses stages.runtime, not another stage"
                )
    return out


def _modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join(parts), path))
    return out


@pytest.mark.parametrize(
    ("module", "path"), _modules(), ids=[m or "autolabel" for m, _ in _modules()]
)
def test_module_follows_the_import_rules(module, path):
    assert violations(module, path.read_text(encoding="utf-8")) == []


LONG = 300
"""Rule 8: modules longer than this say why in their docstring ('Long because ...')."""


@pytest.mark.parametrize(
    ("module", "path"), _modules(), ids=[m or "autolabel" for m, _ in _modules()]
)
def test_long_modules_say_why(module, path):
    text = path.read_text(encoding="utf-8")
    if len(text.splitlines()) <= LONG:
        return
    doc = ast.get_docstring(ast.parse(text)) or ""
    assert "Long because" in doc, f"{module}: {len(text.splitlines())} lines; split it or say why"


def test_the_stages_are_read_from_the_tree():
    # Every stage of the manifest and calibrate; none of the modules they share.
    assert {"extract", "fieldmap", "project", "views", "preview", "split"} <= STAGE_MODULES
    assert "calibrate" in STAGE_MODULES
    assert STAGE_MODULES.isdisjoint({"runtime", "sampling", "pipeline", "options", "video"})


@pytest.mark.parametrize(
    ("module", "source", "broken"),
    [
        ("errors", "from autolabel.transform import Rigid", "errors imports transform"),
        ("transform", "from autolabel.geo import LocalFrame", "transform imports geo"),
        (
            "camera.formats",
            "from autolabel.dataset import write_png",
            "camera.formats imports dataset",
        ),
        ("geo", "import autolabel.camera", "geo imports camera"),
        ("field.io", "from autolabel.dataset import Dataset", "field.io imports dataset"),
        ("label.views", "from autolabel.stages.runtime import Pose", "label.views imports stages"),
        ("recording.gnss", "from autolabel.field import fieldmap", "recording.gnss imports field"),
        ("sync.track", "from autolabel.camera.base import pixel_grid", "sync.track imports camera"),
        ("dataset.files", "from autolabel.geo import LocalFrame", "dataset.files imports geo"),
        ("stages.views", "from autolabel.stages.project import frame_mask", "a stage uses"),
        ("stages.project", "from autolabel.stages.preview import contact_sheet", "a stage uses"),
        ("stages.split", "from autolabel.stages.project import plan_project", "a stage uses"),
        ("stages.views", "from autolabel.stages.split import split_dataset", "a stage uses"),
        ("synth.scene", "from autolabel.stages.pipeline import run", "synth.scene imports stages"),
        (
            "synth.demo",
            "from autolabel.stages.project import project_dataset",
            "synth.demo imports",
        ),
        ("stages.pipeline", "from autolabel.cli.common import say", "nothing imports the CLI"),
        ("label.project", "def f():\n    from autolabel.dataset import read_png", "label.project"),
        ("", "from autolabel.cli import main", "imports the CLI"),
        ("evaluate.run", "from autolabel.stages.project import frame_mask", "evaluate.run imports"),
        ("export.hf", "from autolabel.stages.split import split_dataset", "export.hf imports"),
        ("export.mcap", "from autolabel.cli.common import say", "nothing imports the CLI"),
    ],
)
def test_each_rule_fires_when_broken(module, source, broken):
    found = violations(module, source)
    assert any(broken in v for v in found), found


@pytest.mark.parametrize(
    ("module", "source"),
    [
        ("stages.views", "from autolabel.stages.runtime import Pose"),
        ("stages.pipeline", "from autolabel.stages.project import project_dataset"),
        ("synth.demo", "from autolabel.stages.pipeline import run"),
        ("label.project", "from autolabel.field.ground import CROP"),
        ("cli.run", "from autolabel.stages.pipeline import run"),
        ("dataset.manifest", "from autolabel.atomic import remove_temporaries"),
        ("evaluate.geometry", "from autolabel.stages.runtime import dataset_camera"),
        ("export.mcap", "from autolabel.stages.runtime import dataset_field"),
    ],
)
def test_allowed_imports_pass(module, source):
    assert violations(module, source) == []


def test_public_api_resolves_and_stays_lazy():
    import subprocess
    import sys

    code = (
        "import sys, autolabel, autolabel.camera, autolabel.geo\n"
        "assert 'pyarrow' not in sys.modules and 'rosbags' not in sys.modules, 'heavy import'\n"
        "missing = [n for n in autolabel.__all__ if getattr(autolabel, n, None) is None]\n"
        "assert not missing, missing\n"
        "assert 'autolabel.cli' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
