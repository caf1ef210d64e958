"""Durability of saves: mid-run checkpoints by rename, the final save flushed to disk, and a
process killed at a random point inside the final save leaves the previous checkpoint or the
new save, never half of one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.map_store.folder import FolderMapStore, MapStoreParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.mapstore import MapStore, load_atlas, read_manifest
from slamrt.mapstore import store as store_module
from slamrt.mapstore.settings import StoreDurability


def _grow(atlas: Atlas, n: int, rng: np.random.Generator) -> None:
    for _ in range(n):
        atlas.new_local_map(np.eye(4), rng.normal(size=(200, 3)))


def _fsync_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls: list[int] = []
    real = os.fsync

    def counting(fd: int) -> None:
        calls.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", counting)
    return calls


def test_policy_default_checkpoints_by_rename_and_a_flushed_final_save() -> None:
    default = StoreDurability()
    assert default.durability == "rename" and default.fsync
    assert not default.fsyncs(final=False) and default.fsyncs(final=True)
    assert StoreDurability(durability="fsync").fsyncs(final=False)
    off = StoreDurability(fsync=False, durability="fsync")
    assert not off.fsyncs(final=True) and not off.fsyncs(final=False)
    with pytest.raises(ValueError, match="durability"):
        StoreDurability.model_validate({"durability": "sometimes"})


@pytest.mark.parametrize(("durability", "checkpoint_flushes"), [("rename", False), ("fsync", True)])
def test_the_plugin_flushes_as_the_policy_says(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, durability: str, checkpoint_flushes: bool
) -> None:
    calls = _fsync_calls(monkeypatch)
    params = MapStoreParams(
        output_dir=str(tmp_path / "atlas"), checkpoint_every=2, durability=durability
    )
    store = FolderMapStore(params, SlamContext())
    ctx = SlamContext(atlas=Atlas(dimension=2, sensor="laser2d"))
    _grow(ctx.atlas, 2, np.random.default_rng(0))
    store.checkpoint(ctx)
    assert store.last_save is not None and store.last_save.local_maps == 2
    assert bool(calls) == checkpoint_flushes
    calls.clear()
    _grow(ctx.atlas, 1, np.random.default_rng(1))
    store.save(ctx)
    assert calls  # the final save is flushed whatever the checkpoints do
    assert load_atlas(tmp_path / "atlas").counts()["local_maps"] == 3


def test_a_flushed_save_flushes_the_point_files_an_unflushed_one_left(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    flushed: list[str] = []
    real = store_module.fsync_file

    def spy(path: Path) -> None:
        flushed.append(path.name)
        real(path)

    monkeypatch.setattr(store_module, "fsync_file", spy)
    rng = np.random.default_rng(2)
    atlas = Atlas(dimension=2, sensor="laser2d")
    _grow(atlas, 3, rng)
    MapStore(tmp_path, fsync=False).save(atlas)  # a checkpoint by rename
    unflushed = {Path(e["path"]).name for e in read_manifest(tmp_path / "manifest.json")["points"]}
    assert read_manifest(tmp_path / "manifest.json")["flushed"] is False
    _grow(atlas, 1, rng)
    MapStore(tmp_path).save(atlas)  # the final save: reuses the three point files
    assert set(flushed) == unflushed and len(flushed) == 3
    assert read_manifest(tmp_path / "manifest.json")["flushed"] is True
    flushed.clear()
    MapStore(tmp_path).save(atlas)  # after a flushed save nothing is left to flush
    assert flushed == []
    assert load_atlas(tmp_path).counts()["local_maps"] == 4


# Builds a checkpoint (by rename) with the folder map store, grows the atlas, counts the
# profiler's events of the final save on a scratch copy, then in forked children kills the
# process at random events of that same final save, one copy of the checkpoint each.
KILL_IN_FINAL_SAVE = textwrap.dedent(
    """
    import json, os, shutil, signal, sys
    from pathlib import Path
    import numpy as np
    from slamrt.atlas import Atlas
    from slamrt.components.context import SlamContext
    from slamrt.posegraph.graph import Edge
    from slamrt_plugins.map_store.folder import FolderMapStore, MapStoreParams

    root, trials, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    rng = np.random.default_rng(seed)
    atlas = Atlas(dimension=2, sensor="laser2d")

    def grow(n):
        for _ in range(n):
            previous = max(atlas.graph.nodes, default=None)
            pose = np.eye(4)
            pose[:2, 3] = rng.normal(size=2)
            lm = atlas.new_local_map(pose, rng.normal(size=(int(rng.integers(100, 2000)), 3)))
            if previous is not None:
                atlas.graph.add_edge(Edge(previous, lm.node_id, np.eye(4), np.eye(3)))
            atlas.add_sample(float(lm.node_id), lm.node_id, np.eye(4), "Mapping")

    trace = root / "trace.jsonl"
    trace.write_text('{"step": 1}\\n' * 2000)

    def store_for(folder):
        params = MapStoreParams(
            output_dir=str(folder), trace_path=str(trace), checkpoint_every=4
        )
        return FolderMapStore(params, SlamContext())

    base = root / "base"
    grow(4)
    ctx = SlamContext(atlas=atlas)
    store_for(base).checkpoint(ctx)  # generation 1, by rename
    grow(3)

    events = [0]
    renamed = []  # the event count once the manifest's rename returned
    real_replace = os.replace

    def replace(src, dst):  # the same wrapper in every pass, so the counts match
        real_replace(src, dst)
        if str(dst).endswith("manifest.json"):
            renamed.append(events[0])

    os.replace = replace

    def counter(limit):
        def profile(frame, event, arg):
            events[0] += 1
            if events[0] == limit:
                os.kill(os.getpid(), signal.SIGKILL)
        return profile

    scratch = root / "scratch"
    shutil.copytree(base, scratch)
    sys.setprofile(counter(-1))
    store_for(scratch).save(ctx)
    sys.setprofile(None)
    total, rename_at = events[0], renamed[-1]
    late = trials // 4  # some kills after the manifest's rename (the new save must load)
    kills = sorted(
        [int(k) for k in rng.integers(1, total, size=trials - late)]
        + [int(k) for k in rng.integers(rename_at + 1, total, size=late)]
    )
    results = []
    for k, limit in enumerate(kills):
        folder = root / f"trial-{k}"
        shutil.copytree(base, folder)
        pid = os.fork()
        if pid == 0:
            events[0] = 0
            sys.setprofile(counter(limit))
            store_for(folder).save(ctx)
            sys.setprofile(None)
            os._exit(0)
        _, status = os.waitpid(pid, 0)
        results.append({"folder": str(folder), "event": limit, "status": status})
    print(json.dumps({"total": total, "rename_at": rename_at, "trials": results}))
    """
)


def test_sigkill_inside_the_final_save_leaves_the_checkpoint_or_the_save(tmp_path: Path) -> None:
    if not hasattr(os, "fork") or not hasattr(signal, "SIGKILL"):
        pytest.skip("fork and SIGKILL are POSIX only")
    done = subprocess.run(
        [sys.executable, "-c", KILL_IN_FINAL_SAVE, str(tmp_path), "16", "7"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).parents[3],
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["total"] > 1000  # the save is long enough for kills at many points
    killed = [t for t in report["trials"] if os.WIFSIGNALED(t["status"])]
    assert {os.WTERMSIG(t["status"]) for t in killed} == {signal.SIGKILL}
    assert len(killed) == len(report["trials"])  # every trial died inside the save
    seen = set()
    for trial in killed:
        expected = {1} if trial["event"] < report["rename_at"] - 10 else {1, 2}
        if trial["event"] > report["rename_at"]:
            expected = {2}
        folder = Path(trial["folder"])
        atlas = load_atlas(folder)  # verifies every hash: never half a save
        local_maps = atlas.counts()["local_maps"]
        generation = read_manifest(folder / "manifest.json")["generation"]
        assert (generation, local_maps) in {(1, 4), (2, 7)}, trial
        assert generation in expected, trial
        assert len(atlas.graph.edges) == local_maps - 1
        seen.add(generation)
    assert seen == {1, 2}  # kills landed both before and after the manifest's rename
