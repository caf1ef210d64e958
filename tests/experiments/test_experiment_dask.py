"""``sweep --dask``: the sweep's runs submitted to a Dask scheduler (a LocalCluster here)."""

from __future__ import annotations

import builtins
from dataclasses import replace

import pytest

from slamrt.errors import ConfigError
from slamrt.experiments.sweep import run_sweep
from slamrt.sim.scenario import load_scenario


def tiny_kidnap():
    """The kidnap scenario cut to its start and the kidnapping out of the mapped area."""
    sc = load_scenario("kidnap")
    start, out = sc.steps[0], sc.steps[4]
    return replace(sc, steps=(replace(start, wait=1.0), replace(out, wait=1.0, stop=True)))


def test_sweep_on_a_dask_local_cluster():
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        summary = run_sweep(
            2, dask=cluster.scheduler_address, charts=["slam", "ldso"], scenarios=[tiny_kidnap()]
        )
    assert summary["seeds"] == 2
    assert set(summary["charts"]) == {"slam", "ldso"}
    for info in summary["charts"].values():
        assert info["runs"] == 2 and 0 <= info["correct"] <= 2
    assert sorted((r["chart"], r["seed"]) for r in summary["runs"]) == [
        ("ldso", 0), ("ldso", 1), ("slam", 0), ("slam", 1),
    ]  # fmt: skip


def test_a_missing_dask_is_a_clear_error(monkeypatch):
    real_import = builtins.__import__

    def no_distributed(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    with pytest.raises(ConfigError, match=r"pip install 'slamrt\[dask\]'"):
        run_sweep(1, dask="tcp://127.0.0.1:1", charts=["ldso"], scenarios=[tiny_kidnap()])
