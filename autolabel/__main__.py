"""Run the command line as `python -m autolabel`; `run` is also the `autolabel` script."""

import sys


def run() -> None:
    """Start the command line; a Ctrl-C while it loads ends it quietly, as during a command."""
    try:
        from autolabel.cli import main
    except KeyboardInterrupt:
        sys.stderr.write("autolabel: interrupted\n")
        raise SystemExit(130) from None
    main(prog_name="autolabel")


if __name__ == "__main__":
    run()
