import subprocess
import sys

from click.testing import CliRunner

from autolabel._version import __version__
from autolabel.cli import main


def test_help_and_version():
    runner = CliRunner()
    result = runner.invoke(main, ["--help"])
    assert result.exit_code == 0
    assert "crop-row" in result.output
    result = runner.invoke(main, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_python_m():
    out = subprocess.run(
        [sys.executable, "-m", "autolabel", "--version"], capture_output=True, text=True, check=True
    )
    assert __version__ in out.stdout


def test_a_command_imports_only_what_it_needs():
    """Commands load lazily: `--version` imports no command, `project` not the demo's or the
    exports' or the evaluator's modules."""
    probe = (
        "import sys; from click.testing import CliRunner; from autolabel.cli import main; "
        "invoke = CliRunner().invoke; "
        "assert invoke(main, ['--version']).exit_code == 0; "
        "assert not [m for m in sys.modules if m.startswith('autolabel.cli.')][1:], 'loaded'; "
        "assert 'pyarrow' not in sys.modules; "
        "assert invoke(main, ['project', '--help']).exit_code == 0; "
        "far = ('autolabel.synth', 'autolabel.export', 'autolabel.evaluate', 'distributed'); "
        "assert not [m for m in far if m in sys.modules], sys.modules.keys()"
    )
    subprocess.run([sys.executable, "-c", probe], check=True)


def test_help_lists_every_command_as_click_would_without_importing_one():
    """`autolabel --help` takes the commands' summaries from a table, not their modules."""
    probe = (
        "import sys; from click.testing import CliRunner; from autolabel.cli import main; "
        "lazy = CliRunner().invoke(main, ['--help']).output; "
        "assert not [m for m in sys.modules if m.startswith('autolabel.cli.')][1:], 'loaded'; "
        "assert 'pyarrow' not in sys.modules and 'cv2' not in sys.modules; "
        "main.loaded(); "
        "assert CliRunner().invoke(main, ['--help']).output == lazy, lazy"
    )
    subprocess.run([sys.executable, "-c", probe], check=True)


def test_the_summaries_are_the_commands_own_first_paragraphs():
    import inspect

    from autolabel.cli import _SUMMARIES

    commands = main.loaded()
    assert set(_SUMMARIES) == set(commands)
    for name, command in commands.items():
        first = inspect.cleandoc(command.help or "").split("\n\n")[0]
        assert _SUMMARIES[name] == " ".join(first.split()), name


def test_ctrl_c_while_the_command_line_loads_is_one_line():
    """The `autolabel` script's start: a Ctrl-C during its imports is no traceback."""
    probe = (
        "import builtins; real = builtins.__import__\n"
        "def hit(name, *args, **kwargs):\n"
        "    if name == 'autolabel.cli':\n"
        "        raise KeyboardInterrupt\n"
        "    return real(name, *args, **kwargs)\n"
        "builtins.__import__ = hit\n"
        "from autolabel.__main__ import run\n"
        "run()\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 130, done.stderr
    assert done.stderr == "autolabel: interrupted\n"


def test_progress_off_a_terminal_is_plain_rare_lines(capsys, monkeypatch):
    from autolabel.cli import common

    with common.progress(10, "project", quiet=False, unit="frame") as advance:
        for _ in range(10):
            advance(1)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2  # pytest's stderr is no terminal: a line at the start and the end
    assert lines[0] == "project: started of 10 frame"
    assert lines[1].startswith("project: 10/10 frame (")
    monkeypatch.setattr(common, "LINE_EVERY_S", 0.0)
    with common.progress(None, "reading", quiet=False, unit="msg") as advance:
        advance(3)
        advance(4)
    assert capsys.readouterr().err.splitlines()[-1].startswith("reading: 7 msg (")
    with common.progress(5, "quiet", quiet=True) as advance:
        advance(5)
    assert capsys.readouterr().err == ""
