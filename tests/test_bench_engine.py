"""``slamrt bench engine``: the figures exist, and the fast path beats bare python-statemachine."""

from __future__ import annotations

import json

from slamrt.bench import median_batch_us
from slamrt.bench.engine import bench_engine
from slamrt.cli import main

KEYS = {"engine_steady_us", "engine_transition_us", "bare_send_us", "ratio_steady"}


def test_bench_engine_json(capsys):
    try:
        main(
            [
                "bench",
                "engine",
                "--json",
                "--batches",
                "3",
                "--fast-batch",
                "300",
                "--slow-batch",
                "10",
            ]
        )
    except SystemExit as exc:
        assert exc.code in (0, None)
    data = json.loads(capsys.readouterr().out)
    assert KEYS <= set(data)
    assert all(data[k] > 0 for k in KEYS)
    assert data["ratio_steady"] == round(data["engine_steady_us"] / data["bare_send_us"], 4)


def test_engine_steady_state_is_at_most_a_quarter_of_a_bare_send():
    result = bench_engine(batches=5, fast_batch=500, slow_batch=20)
    assert result.ratio_steady <= 0.25, result
    # a transition every frame goes through the machine: dearer than the steady fast path
    assert result.engine_transition_us > result.engine_steady_us


def test_median_batch_us_counts_repetitions():
    calls = []
    us = median_batch_us(lambda n: calls.append(n), batches=4, size=7)
    assert calls == [7, 7, 7, 7] and us >= 0
