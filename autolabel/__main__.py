"""Run the command line as `python -m autolabel`; `run` is also the `autolabel` script."""

import signal
import sys


def run() -> None:
    """Start the command line; a Ctrl-C while it loads ends it quietly, as during a command.

    Once the command has finished (its exit code decided), a Ctrl-C no longer changes the
    outcome: the interpreter's shutdown (a Dask cluster's and the worker pools' finalizers)
    runs with SIGINT ignored, where it would otherwise end the process by the signal.
    """
    try:
        from autolabel.cli import main
    except KeyboardInterrupt:
        sys.stderr.write("autolabel: interrupted\n")
        raise SystemExit(130) from None
    try:
        main(prog_name="autolabel")
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    run()
