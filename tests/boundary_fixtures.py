"""Frames painted from known labels, for the tests of boundaries drawn by the image
(`autolabel.synth.painted`, shared with benchmarks/bench_boundary.py)."""

from autolabel.synth.painted import MAP, WavyRows, paint

__all__ = ["MAP", "WavyRows", "paint"]
