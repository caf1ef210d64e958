"""A run killed with SIGKILL at a random moment leaves a store that loads, consistently."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from slamrt.mapstore import MANIFEST, load_atlas, read_manifest

# Grows an atlas (resuming the saved one) and checkpoints after every new local map, forever.
WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from slamrt.atlas import Atlas
    from slamrt.mapstore import MapStore
    from slamrt.posegraph.graph import Edge

    store = MapStore(sys.argv[1])
    atlas = store.load() if store.exists() else Atlas(dimension=2, sensor="laser2d")
    rng = np.random.default_rng(int(sys.argv[2]))
    trace = sys.argv[1] + ".trace.jsonl"
    first = True
    while True:
        previous = max(atlas.graph.nodes, default=None)
        pose = np.eye(4)
        pose[:2, 3] = rng.normal(size=2)
        lm = atlas.new_local_map(pose, rng.normal(size=(int(rng.integers(100, 3000)), 3)))
        if previous is not None:
            atlas.graph.add_edge(Edge(previous, lm.node_id, np.eye(4), np.eye(3)))
        for k in range(3):
            atlas.add_sample(float(k), lm.node_id, np.eye(4), "Mapping")
        with open(trace, "a") as handle:
            handle.write('{"step": %d}\\n' % len(atlas.graph.nodes) * 50)
        store.save(atlas, config_text="[run]\\nseed = 1\\n", trace_path=trace)
        if first:
            print("ready", flush=True)
            first = False
    """
)


def _check_consistent(folder: Path) -> int:
    atlas = load_atlas(folder)
    n = len(atlas.graph.nodes)
    assert len(atlas.local_maps) == n
    assert len(atlas.graph.edges) == max(n - 1, 0)
    assert len(atlas.trajectory) == 3 * n
    assert read_manifest(folder / MANIFEST)["counts"]["nodes"] == n
    assert sorted(atlas.graph.nodes) == list(range(n))
    return n


def test_sigkill_at_random_moments_leaves_a_loadable_store(tmp_path: Path) -> None:
    if not hasattr(signal, "SIGKILL"):
        pytest.skip("SIGKILL is POSIX only")
    folder = tmp_path / "atlas"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    rng = np.random.default_rng(1234)
    counts = []
    for kill in range(6):
        proc = subprocess.Popen(
            [sys.executable, str(script), str(folder), str(kill)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            line = proc.stdout.readline() if proc.stdout else ""
            assert line.strip() == "ready", proc.stderr.read() if proc.stderr else ""
            time.sleep(float(rng.uniform(0.02, 0.6)))
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        counts.append(_check_consistent(folder))
    # Each run resumed from what the previous one left, so the atlas only grew.
    assert counts == sorted(counts) and counts[-1] > counts[0]
    leftovers = [p.name for p in folder.iterdir() if p.name.startswith("gen-")]
    assert len(leftovers) >= 1


SIZE_LIMITED_SAVE = textwrap.dedent(
    """
    import resource, sys
    from slamrt.errors import MapStoreError
    from slamrt.mapstore import MapStore
    from tests.unit.mapstore.test_mapstore import random_atlas

    store = MapStore(sys.argv[1], fsync=False)
    store.save(random_atlas(3))
    resource.setrlimit(resource.RLIMIT_FSIZE, (600, 600))  # files over 600 B fail: EFBIG
    try:
        store.save(random_atlas(12, seed=1))
    except MapStoreError as exc:
        print(exc)
    """
)


def test_a_full_disk_names_the_file_and_the_checkpoint_that_loads(tmp_path: Path) -> None:
    folder = tmp_path / "atlas"
    done = subprocess.run(
        [sys.executable, "-c", SIZE_LIMITED_SAVE, str(folder)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).parents[3],
    )
    message = done.stdout.strip()
    assert done.returncode == 0, done.stderr
    assert "File too large" in message and str(folder) in message
    assert message.endswith(f"the atlas in {folder} keeps checkpoint gen-000001, which loads")
    assert load_atlas(folder).counts()["local_maps"] == 3
