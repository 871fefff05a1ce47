import importlib.util
from pathlib import Path

from autolabel.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _reference():
    spec = importlib.util.spec_from_file_location(
        "gen_cli_docs", ROOT / "scripts" / "gen_cli_docs.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_command_has_help():
    for name, cmd in main.loaded().items():
        assert (cmd.help or "").strip(), f"autolabel {name} has no help text"
        for param in cmd.params:
            if param.param_type_name == "option":
                assert param.help, f"autolabel {name} {param.opts[0]} has no help text"


def test_cli_reference_is_current():
    current = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert current == _reference().render(), (
        "docs/cli.md is out of date: run 'python scripts/gen_cli_docs.py'"
    )


def test_readme_commands_match_ci():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "python -m pytest -q" in readme
    assert "python -m pytest -q" in ci
