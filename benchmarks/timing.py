"""The benchmarks' one timing loop (imported by the bench_*.py scripts beside it)."""

import math
import time
from collections.abc import Callable
from typing import Any


def best_ms(
    fn: Callable[[], Any],
    repeat: int = 5,
    number: int = 1,
    *,
    clock: Callable[[], float] = time.perf_counter,
    warm_up: bool = True,
) -> float:
    """Return the best time per call (ms) of `repeat` rounds of `number` calls of `fn`.

    One call first warms caches and page faults up (unless `warm_up` is False). `clock` is
    wall time by default; `time.process_time` gives CPU time, which a busy machine does not
    inflate for single-threaded work.
    """
    if warm_up:
        fn()
    best = math.inf
    for _ in range(repeat):
        t = clock()
        for _ in range(number):
            fn()
        best = min(best, (clock() - t) / number)
    return best * 1e3
