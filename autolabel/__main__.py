"""Run the command line as `python -m autolabel`."""

from autolabel.cli import main

main(prog_name="autolabel")
