"""Saved atlases with re-computed hashes but bad values or headers are refused, naming the file
and the field."""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import MapStoreError
from slamrt.mapstore import MANIFEST, load_atlas, save_atlas
from slamrt.mapstore.manifest import MAX_JSON_DEPTH
from tests.unit.mapstore.test_mapstore import random_atlas


def saved(tmp_path: Path, dimension: int = 2) -> Path:
    folder = tmp_path / "atlas"
    save_atlas(random_atlas(dimension=dimension), folder)
    return folder


def rewrite(folder: Path, rel: str, data: bytes) -> None:
    """Replace a stored file and put its new sha256 in the manifest (a crafted atlas)."""
    (folder / rel).write_bytes(data)
    manifest = json.loads((folder / MANIFEST).read_text())
    digest = hashlib.sha256(data).hexdigest()
    for entry in [*manifest["files"].values(), *manifest["points"]]:
        if entry["path"] == rel:
            entry["sha256"] = digest
    (folder / MANIFEST).write_text(json.dumps(manifest))


def tamper(folder: Path, name: str, change: Callable[[np.ndarray], None]) -> str:
    manifest = json.loads((folder / MANIFEST).read_text())
    rel = manifest["files"][name]["path"]
    array = np.load(folder / rel)
    change(array)
    buffer = io.BytesIO()
    np.save(buffer, array)
    rewrite(folder, rel, buffer.getvalue())
    return rel


def set_manifest(folder: Path, key: str, value: object) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest[key] = value
    (folder / MANIFEST).write_text(json.dumps(manifest))


def _nan_pose(a: np.ndarray) -> None:
    a[1, 0, 3] = np.nan


def _scaled_pose(a: np.ndarray) -> None:
    a[2, :3, :3] *= 2.0


def _self_loop(a: np.ndarray) -> None:
    a[0] = 0  # edge 0 goes 0 -> 1; now 0 -> 0 after edges_target is changed


def _inf_info(a: np.ndarray) -> None:
    a[0, 0, 0] = np.inf


def _asym_info(a: np.ndarray) -> None:
    a[0, 0, 1] = 5.0


def _negative_info(a: np.ndarray) -> None:
    a[0] = -np.eye(len(a[0]))


@pytest.mark.parametrize(
    ("name", "change", "message"),
    [
        ("nodes_pose", _nan_pose, r"field nodes_pose \(row 1\): 1 row\(s\) hold NaN"),
        ("nodes_pose", _scaled_pose, r"field nodes_pose \(row 2\): .* not rigid"),
        ("edges_information", _inf_info, r"field edges_information \(row 0\): .*NaN or infinite"),
        ("edges_information", _asym_info, r"field edges_information \(row 0\): .*not symmetric"),
        ("edges_information", _negative_info, r"edges_information \(row 0\): .*semi-definite"),
        ("edges_target", _self_loop, r"field edges_source \(row 0\): edge from node 0 to itself"),
        ("traj_node", lambda a: a.__setitem__(0, 99), r"field traj_node \(row 0\): names node 99"),
        ("nodes_map", lambda a: a.__setitem__(0, -3), r"field nodes_map \(row 0\): map id -3"),
        ("edges_kind", lambda a: a.__setitem__(0, 50), r"field edges_kind \(row 0\): code 50"),
    ],
)
def test_bad_values_are_refused(
    tmp_path: Path, name: str, change: Callable[[np.ndarray], None], message: str
) -> None:
    folder = saved(tmp_path)
    rel = tamper(folder, name, change)
    with pytest.raises(MapStoreError, match=message) as info:
        load_atlas(folder)
    assert info.value.path is not None and info.value.path.endswith(".npy")
    assert name in rel


def test_nan_map_points_name_the_points_file(tmp_path: Path) -> None:
    folder = saved(tmp_path)
    manifest = json.loads((folder / MANIFEST).read_text())
    entry = next(e for e in manifest["points"] if e["bytes"] > 200)
    points = np.load(folder / entry["path"])
    points[0, 1] = np.nan
    buffer = io.BytesIO()
    np.save(buffer, points)
    rewrite(folder, entry["path"], buffer.getvalue())
    with pytest.raises(MapStoreError, match="hold NaN or infinite values") as info:
        load_atlas(folder)
    assert str(info.value).startswith(str(folder / entry["path"]))


@pytest.mark.parametrize("value", [12345, -1, "0", 1.5, True, [0]])
def test_current_map_must_be_a_map(tmp_path: Path, value: object) -> None:
    folder = saved(tmp_path)
    set_manifest(folder, "current_map", value)
    with pytest.raises(MapStoreError, match=r"manifest\.json: field current_map: .* is not a map"):
        load_atlas(folder)


def test_npy_header_declaring_huge_shape_is_refused_before_allocating(tmp_path: Path) -> None:
    folder = saved(tmp_path)
    manifest = json.loads((folder / MANIFEST).read_text())
    rel = manifest["files"]["nodes_pose"]["path"]
    buffer = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**12, 4, 4)}
    np.lib.format.write_array_header_1_0(buffer, header)
    rewrite(folder, rel, buffer.getvalue() + b"\0" * 128)
    with pytest.raises(MapStoreError, match=r"declares shape \(1000000000000, 4, 4\)"):
        load_atlas(folder)


def test_deep_manifest_is_refused_without_recursion(tmp_path: Path) -> None:
    folder = saved(tmp_path)
    (folder / MANIFEST).write_text("[" * 200_000)
    with pytest.raises(
        MapStoreError, match=f"nests 200000 levels deep \\(at most {MAX_JSON_DEPTH}"
    ):
        load_atlas(folder)


def test_fifo_in_the_store_is_not_read(tmp_path: Path) -> None:
    folder = saved(tmp_path)
    manifest = json.loads((folder / MANIFEST).read_text())
    rel = manifest["files"]["nodes_time"]["path"]
    (folder / rel).unlink()
    os.mkfifo(folder / rel)
    with pytest.raises(MapStoreError, match="not a regular file"):
        load_atlas(folder)
    (folder / MANIFEST).unlink()
    os.mkfifo(folder / MANIFEST)
    with pytest.raises(MapStoreError, match=r"manifest\.json: manifest\.json is not a regular"):
        load_atlas(folder)


@pytest.mark.parametrize("dimension", [2, 3])
def test_valid_atlases_still_load(tmp_path: Path, dimension: int) -> None:
    folder = saved(tmp_path, dimension)
    assert load_atlas(folder).counts()["nodes"] == 6
