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
    with pytest.raises(
        DataError, match="bad ply reader parameters: option period: Input should be greater"
    ):
        open_source(folder, format="ply", params={"period": -1})
    with pytest.raises(DataError, match="the ply reader has no option 'topic'; its options: "):
        open_source(folder, format="ply", params={"topic": "/scan"})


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


def test_source_table_in_the_config(tmp_path: Path) -> None:
    from slamrt.config import load_config
    from slamrt.config.model import SourceConfig
    from slamrt.config.write import config_to_toml
    from slamrt.errors import ConfigError
    from slamrt.io.sources import ReaderOptionError

    good = tmp_path / "good.toml"
    good.write_text('[source]\nformat = "rosbag"\ntopic = "/scan_rear"\n')
    config = load_config(good)
    assert config.source.format == "rosbag" and config.source.options == {"topic": "/scan_rear"}
    again = tmp_path / "again.toml"
    again.write_text(config_to_toml(config))
    assert load_config(again) == config  # config.toml reproduces the reader options
    typo = tmp_path / "typo.toml"
    typo.write_text('chart = "slam"\n[source]\ntopc = "/scan"\n')
    with pytest.raises(ConfigError, match=r"typo\.toml:3: source\.topc: unknown key.*"
                       r"\(did you mean 'topic'\?\)"):  # fmt: skip
        load_config(typo)
    # the table checked against the named reader's Params (without the config's plugin cost)
    with pytest.raises(ReaderOptionError, match=r"unknown key; valid keys \(the carmen"):
        SourceConfig.from_table({"format": "carmen", "topic": "/scan"})
    with pytest.raises(ReaderOptionError, match=r"Input should be 'auto'") as exc:
        SourceConfig.from_table({"format": "carmen", "odometry": "sideways"})
    assert exc.value.key == ("odometry",)
    with pytest.raises(ReaderOptionError, match=r"unknown data format 'carmn'.*'carmen'"):
        SourceConfig.from_table({"format": "carmn"})
    plain = config.model_copy(update={"source": SourceConfig()})
    assert "source" not in plain.to_toml_dict()  # no options: no [source] table written


def test_run_without_a_valid_frame_exits_1_with_the_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from slamrt.cli import main

    log = tmp_path / "broken.log"
    log.write_text("".join(f"FLASER 180 1.0 1.0 0 0 0 0 0 0 {k} host {k}\n" for k in range(40)))
    with pytest.raises(SystemExit) as exc:
        main(["run", str(log), "-o", str(tmp_path / "out"), "-q", "--no-plot"])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "reader carmen" in err  # what was chosen, at the start
    assert "frames skipped: 40" in err and "40 x malformed FLASER line" in err
    assert "no valid frame read (40 x malformed FLASER line)" in err
    with pytest.raises(SystemExit) as exc:
        main(["run", str(log), "-o", str(tmp_path / "o2"), "-q", "--topic", "/scan"])
    assert exc.value.code == 1
    assert "the carmen reader has no option 'topic'" in capsys.readouterr().err
