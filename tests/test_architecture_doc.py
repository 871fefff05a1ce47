"""docs/architecture.md names every module of the tree, each in the row of its own package."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "autolabel"
DOC = ROOT / "docs" / "architecture.md"


def tree_rows() -> dict[str, str]:
    """Return the rows of the doc's tree table: first cell (`pkg/` or `module.py`) -> row."""
    text = DOC.read_text()
    table = text.split("## The tree", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.splitlines():
        cells = line.split("|")
        if len(cells) < 3 or not cells[1].strip().startswith("`"):
            continue
        for key in re.findall(r"`([^`]+)`", cells[1]):
            rows[key] = line
    return rows


def modules() -> list[Path]:
    """Return every module of the package, as paths relative to autolabel/."""
    return sorted(
        p.relative_to(PACKAGE)
        for p in PACKAGE.rglob("*.py")
        if p.name != "__init__.py" and "msgdefs" not in p.parts
    )


def names(row: str, module: Path) -> bool:
    """Whether a row names a module (as `name.py`, or `name` in a list of modules)."""
    stem = module.stem
    return bool(re.search(rf"`{re.escape(stem)}(\.py)?`|\b{re.escape(stem)}\.py\b", row))


def problems(rows: dict[str, str], found: list[Path]) -> list[str]:
    """Return one line per module the rows do not name in its own package's row."""
    out = []
    for module in found:
        key = module.name if len(module.parts) == 1 else f"{module.parts[0]}/"
        row = rows.get(key)
        if row is not None and names(row, module):
            continue
        where = f"autolabel/{module.as_posix()}"
        elsewhere = [k for k, r in rows.items() if k != key and f"`{module.name}`" in r]
        if row is None:
            out.append(f"{where}: docs/architecture.md has no row `{key}` for it; add one")
        elif elsewhere and len(module.parts) > 1:
            out.append(
                f"{where}: named in the `{elsewhere[0]}` row of docs/architecture.md but "
                f"lives in `{key}`; name it in that row"
            )
        else:
            out.append(
                f"{where}: not named in the `{key}` row of docs/architecture.md; add "
                f"`{module.name}` with what it owns"
            )
    return out


def test_every_module_is_named_in_its_packages_row():
    assert not (found := problems(tree_rows(), modules())), "\n".join(found)


def test_the_check_names_a_missing_or_misplaced_module():
    rows = {"a/": "| `a/` | `one.py`, `two.py` |", "b/": "| `b/` | `three.py` |"}
    found = [Path("a/one.py"), Path("a/three.py"), Path("b/four.py"), Path("top.py")]
    assert problems(rows, found) == [
        "autolabel/a/three.py: named in the `b/` row of docs/architecture.md but lives in "
        "`a/`; name it in that row",
        "autolabel/b/four.py: not named in the `b/` row of docs/architecture.md; add "
        "`four.py` with what it owns",
        "autolabel/top.py: docs/architecture.md has no row `top.py` for it; add one",
    ]
    assert not names("| `x/` | `samples_more.py` |", Path("x/samples.py"))
