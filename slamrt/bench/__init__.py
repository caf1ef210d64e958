"""Benchmarks behind ``slamrt bench <name>``: one module per bench, ``slamrt.bench.<name>``.

Each bench module holds a library function that measures and returns a result object (with
``as_json()``), and ``register(bench_app: typer.Typer) -> None`` that adds its subcommand to the
``bench`` group. ``slamrt.commands.bench.BENCH_MODULES`` lists the modules; to add a bench,
create ``slamrt/bench/<name>.py`` and add ``"<name>"`` to that list.

Timing conventions shared by the benches (:func:`median_batch_us`): ``time.perf_counter_ns``,
many repetitions grouped in batches, the garbage collector paused during a batch, and the
median over batches of the mean time per repetition.
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable


def median_batch_us(run_batch: Callable[[int], None], *, batches: int, size: int) -> float:
    """Median over ``batches`` of the microseconds per repetition of ``run_batch(size)``.

    ``run_batch(n)`` must perform ``n`` repetitions of the operation being measured.
    """
    per_rep: list[float] = []
    enabled = gc.isenabled()
    for _ in range(batches):
        gc.disable()
        try:
            start = time.perf_counter_ns()
            run_batch(size)
            elapsed = time.perf_counter_ns() - start
        finally:
            if enabled:
                gc.enable()
        per_rep.append(elapsed / size / 1000.0)
    return statistics.median(per_rep)
