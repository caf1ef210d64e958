"""Opening a data path: sniffing, the format override, entry points, errors that list formats."""

from __future__ import annotations

import gzip
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from slamrt.components.registry import check_data_source_class
from slamrt.errors import DataError
from slamrt.io import sources
from slamrt.io.sources import available_formats, detect_format, load_reader, open_source

BUILTIN = ["carmen", "kitti", "pcd", "ply", "rosbag"]


def test_builtin_readers_come_from_entry_points() -> None:
    eps = {ep.name: ep for ep in entry_points(group="slamrt.data_source")}
    assert set(BUILTIN) <= set(eps)
    assert set(BUILTIN) <= set(available_formats())
    for name in BUILTIN:
        cls = load_reader(name)
        assert cls is eps[name].load() and cls.name == name
        check_data_source_class(cls, name=name)  # fulfils roles.DataSource


def test_sniffing_by_suffix_and_content(tmp_path: Path) -> None:
    flaser = "FLASER 3 1 1 1 0 0 0 0 0 0 1.0 host 1.0\n"
    (tmp_path / "a.clf").write_text("# a comment only\n")
    (tmp_path / "b.txt").write_text("ODOM 0 0 0 0 0 0 0.5 host 0.5\n" + flaser)
    with gzip.open(tmp_path / "c.gz", "wt") as f:
        f.write(flaser)
    (tmp_path / "d.log.gz").write_bytes(b"not gzip at all")
    for name in ("a.clf", "b.txt", "c.gz", "d.log.gz"):
        assert detect_format(tmp_path / name) == "carmen", name
    velodyne = tmp_path / "seq" / "velodyne"
    velodyne.mkdir(parents=True)
    np.zeros((2, 4), "<f4").tofile(velodyne / "000000.bin")
    assert detect_format(tmp_path / "seq") == "kitti"
    (tmp_path / "bag2").mkdir()
    (tmp_path / "bag2" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert detect_format(tmp_path / "bag2") == "rosbag"
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n")
    assert detect_format(tmp_path / "x.bag") == "rosbag"
    (tmp_path / "y.mcap").write_bytes(b"")
    assert detect_format(tmp_path / "y.mcap") == "rosbag"


def test_unknown_and_unrecognised(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(DataError, match="cannot tell the data format .*installed: carmen, kitti"):
        detect_format(tmp_path / "notes.txt")
    with pytest.raises(DataError, match=r"unknown data format 'velodyne'; installed: carmen, "):
        open_source(tmp_path / "notes.txt", format="velodyne")
    with pytest.raises(DataError, match="no such file or folder"):
        open_source(tmp_path / "missing.log")
    with pytest.raises(DataError, match="not a laser log"):
        list(open_source(tmp_path / "notes.txt", format="carmen"))


def test_format_override_and_params(tmp_path: Path) -> None:
    folder = tmp_path / "clouds"
    folder.mkdir()
    np.zeros((3, 4), "<f4").tofile(folder / "a.bin")
    (folder / "b.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n1 2 3\n"
    )
    assert detect_format(folder) == "kitti"  # built-in order: kitti before ply
    src = open_source(folder, format="ply", params={"period": 0.5})
    assert src.name == "ply" and [m.points.tolist() for m in src] == [[[1.0, 2.0, 3.0]]]
    with pytest.raises(DataError, match="bad ply reader parameters"):
        open_source(folder, format="ply", params={"period": -1})


def test_a_broken_reader_plugin_does_not_hide_the_others(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = sources._entry_points

    class Broken:
        name = "zzz"

        def load(self) -> type:
            raise ImportError("no module named zzz_reader")

    monkeypatch.setattr(sources, "_entry_points", lambda: {**real(), "zzz": Broken()})
    path = tmp_path / "a.log"
    path.write_text("FLASER 3 1 1 1 0 0 0 0 0 0 1.0 host 1.0\n")
    assert detect_format(path) == "carmen"
    (tmp_path / "x.txt").write_text("?\n")
    with pytest.raises(DataError, match="data format 'zzz' cannot be loaded: no module named"):
        detect_format(tmp_path / "x.txt")
