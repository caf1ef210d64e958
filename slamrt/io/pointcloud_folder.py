"""Folders of PLY or PCD point clouds, one scan per file in name order (our own small readers).

PLY: ``ascii``, ``binary_little_endian`` and ``binary_big_endian``; the ``vertex`` element's
``x y z`` (any numeric type) are read, other properties and elements are passed over (a list
property before or inside ``vertex`` cannot be skipped in binary files and is an error).
PCD (v0.5 to v0.7): ``DATA ascii`` and ``binary`` with fields ``x y z`` of any ``SIZE/TYPE/
COUNT``; ``binary_compressed`` is refused with a clear message. Points stay as stored (NaN
included: the preprocessor removes them). Times come from ``times.txt`` in the folder, else
``index * period``. A path to a single file is a one-scan sequence.

A file that cannot be read is reported in ``skipped`` (file, and header line when known) and
left out; ``strict=True`` raises the DataError instead.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
import pydantic

from slamrt.errors import DataError
from slamrt.io.sources import DataSourceBase, SourceParams
from slamrt.measurement import Measurement

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_BYTE_ORDERS = {"binary_little_endian": "<", "binary_big_endian": ">"}
_PLY_FORMATS = ("ascii", *_PLY_BYTE_ORDERS)


class FolderParams(SourceParams):
    """Options of the point-cloud folder readers."""

    period: float = pydantic.Field(
        0.1, gt=0, description="Seconds between scans when the folder has no times.txt."
    )


@dataclass
class _PlyElement:
    """One ``element`` of a PLY header: its properties as (name, dtype code or "list")."""

    name: str
    count: int
    line: int
    properties: list[tuple[str, str]] = field(default_factory=list)


def _header(f: IO[bytes], path: Path, end: str, first: int = 1) -> list[tuple[int, list[str]]]:
    """Header lines as (line number, words) up to and including the one starting with ``end``."""
    lines = []
    for lineno in range(first, first + 10_000):
        raw = f.readline()
        if not raw:
            raise DataError(f"header ends before '{end}'", path=path, line=lineno)
        words = raw.decode("ascii", errors="replace").split()
        lines.append((lineno, words))
        if words and words[0] == end:
            return lines
    raise DataError("header too long", path=path)


def read_ply(path: Path) -> np.ndarray:
    """The (N, 3) float64 vertex positions of a PLY file."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise DataError("not a PLY file (first line must be 'ply')", path=path, line=1)
        header = _header(f, path, "end_header", first=2)
        fmt: str | None = None
        elements: list[_PlyElement] = []
        for lineno, w in header:
            if not w or w[0] in ("comment", "obj_info", "end_header"):
                continue
            if w[0] == "format" and len(w) >= 2 and w[1] in _PLY_FORMATS:
                fmt = w[1]
            elif w[0] == "element" and len(w) == 3 and w[2].isdigit():
                elements.append(_PlyElement(w[1], int(w[2]), lineno))
            elif w[0] == "property" and elements and len(w) == 3 and w[1] in _PLY_TYPES:
                elements[-1].properties.append((w[2], _PLY_TYPES[w[1]]))
            elif w[0] == "property" and elements and len(w) == 5 and w[1] == "list":
                elements[-1].properties.append((w[4], "list"))
            else:
                raise DataError(
                    f"unexpected PLY header line {' '.join(w)!r}", path=path, line=lineno
                )
        if fmt is None:
            raise DataError("PLY header has no supported 'format' line", path=path)
        names = [el.name for el in elements]
        if "vertex" not in names:
            raise DataError("PLY file has no 'vertex' element", path=path)
        vertex = elements[names.index("vertex")]
        props = [p for p, _ in vertex.properties]
        if not {"x", "y", "z"} <= set(props):
            raise DataError("PLY vertex needs properties x, y, z", path=path, line=vertex.line)
        before = elements[: names.index("vertex")]
        if fmt == "ascii":
            skip = sum(el.count for el in before)
            for _ in range(skip):
                f.readline()
            cols = [props.index(c) for c in "xyz"]
            try:
                data = np.loadtxt(f, max_rows=vertex.count, usecols=cols, ndmin=2, dtype=np.float64)
            except ValueError as e:
                raise DataError(f"bad ASCII vertex data ({e})", path=path) from e
        else:
            order = _PLY_BYTE_ORDERS[fmt]
            for el in [*before, vertex]:
                if any(t == "list" for _, t in el.properties):
                    msg = f"binary PLY: list property in element '{el.name}' before the vertices"
                    raise DataError(msg, path=path, line=el.line)
            dtypes = [np.dtype([(p, order + t) for p, t in el.properties]) for el in before]
            f.seek(sum(d.itemsize * el.count for d, el in zip(dtypes, before, strict=True)), 1)
            dtype = np.dtype([(p, order + t) for p, t in vertex.properties])
            size = dtype.itemsize * vertex.count
            raw = f.read(size)
            if len(raw) < size:
                msg = f"file ends early: {vertex.count} vertices need {size} B"
                raise DataError(msg, path=path)
            rec = np.frombuffer(raw, dtype=dtype)
            data = np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)
    if len(data) != vertex.count:
        raise DataError(f"{len(data)} vertices found, header says {vertex.count}", path=path)
    return data.reshape(-1, 3)


def read_pcd(path: Path) -> np.ndarray:
    """The (N, 3) float64 x y z of a PCD file."""
    with open(path, "rb") as f:
        header = _header(f, path, "DATA")
        fields: dict[str, list[str]] = {}
        for _, w in header:
            if w and not w[0].startswith("#"):
                fields[w[0]] = w[1:]
        names = fields.get("FIELDS", [])
        n = len(names)
        sizes = fields.get("SIZE", [])
        types = fields.get("TYPE", [])
        counts = fields.get("COUNT", ["1"] * n)
        if not {"x", "y", "z"} <= set(names):
            raise DataError("PCD needs FIELDS x y z", path=path)
        if not (len(sizes) == len(types) == len(counts) == n):
            raise DataError("PCD FIELDS, SIZE, TYPE and COUNT lengths differ", path=path)
        try:
            points = int(fields.get("POINTS", [0])[0])
        except ValueError as e:
            raise DataError("PCD POINTS must be an integer", path=path) from e
        mode = fields["DATA"][0] if fields["DATA"] else ""
        kind = {"F": "f", "I": "i", "U": "u"}
        cols, dtype_fields = [], []
        for k, (name, size, typ, count) in enumerate(zip(names, sizes, types, counts, strict=True)):
            if typ not in kind or not size.isdigit() or not count.isdigit():
                raise DataError(f"PCD field {name!r}: bad TYPE/SIZE/COUNT", path=path)
            dtype_fields.append((f"f{k}_{name}", f"<{kind[typ]}{size}", (int(count),)))
            cols.append(int(count))
        if mode == "ascii":
            starts = np.cumsum([0, *cols])
            use = [int(starts[names.index(c)]) for c in "xyz"]
            try:
                data = np.loadtxt(f, usecols=use, ndmin=2, dtype=np.float64, max_rows=points)
            except ValueError as e:
                raise DataError(f"bad ASCII point data ({e})", path=path) from e
        elif mode == "binary":
            dtype = np.dtype(dtype_fields)
            raw = f.read(dtype.itemsize * points)
            if len(raw) < dtype.itemsize * points:
                msg = f"file ends early: {points} points need {dtype.itemsize * points} B"
                raise DataError(msg, path=path)
            rec = np.frombuffer(raw, dtype=dtype)
            data = np.stack(
                [rec[f"f{names.index(c)}_{c}"][:, 0].astype(np.float64) for c in "xyz"], axis=1
            )
        elif mode == "binary_compressed":
            raise DataError(
                "PCD DATA binary_compressed is not supported; save as binary or ascii "
                "(e.g. pcl_convert_pcd_ascii_binary in.pcd out.pcd 1)",
                path=path,
            )
        else:
            raise DataError(f"unknown PCD DATA {mode!r} (ascii or binary expected)", path=path)
    if len(data) != points:
        raise DataError(f"{len(data)} points found, header says {points}", path=path)
    return data.reshape(-1, 3)


class _CloudFolder(DataSourceBase):
    """A folder (or one file) of point clouds with suffix ``suffix``."""

    suffix = ""
    dimension = 3
    Params = FolderParams
    params: FolderParams

    def __init__(self, path: str | Path, params: dict | None = None) -> None:
        super().__init__(path, params)
        if self.path.is_file():
            self.files = [self.path]
        else:
            self.files = sorted(self.path.glob(f"*{self.suffix}"))
        if not self.files:
            raise DataError(f"no {self.suffix} files in the folder", path=self.path)
        times = self.path / "times.txt" if self.path.is_dir() else None
        if times is not None and times.is_file():
            self.times = np.loadtxt(times, ndmin=1, dtype=float)
            if len(self.times) != len(self.files):
                msg = f"times.txt has {len(self.times)} times for {len(self.files)} scans"
                raise DataError(msg, path=times)
        else:
            self.times = np.arange(len(self.files)) * self.params.period

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if path.is_file():
            return path.suffix.lower() == cls.suffix
        return path.is_dir() and any(path.glob(f"*{cls.suffix}"))

    def __len__(self) -> int:
        return len(self.files)

    def _read(self, path: Path) -> np.ndarray:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Measurement]:
        self.skipped, self._last_time = [], None
        index = 0
        for k, file in enumerate(self.files):
            try:
                points = self._read(file)
            except DataError as e:
                self._skip(f"{e.message}; scan left out", path=file, line=e.line)
                continue
            except OSError as e:
                self._skip(f"cannot read ({e}); scan left out", path=file)
                continue
            if not self._in_order(float(self.times[k]), path=file):
                continue
            yield Measurement(index, float(self.times[k]), points, dimension=3, source=str(file))
            index += 1


class PlyFolder(_CloudFolder):
    """A folder of ``.ply`` scans."""

    name = "ply"
    suffix = ".ply"

    def _read(self, path: Path) -> np.ndarray:
        return read_ply(path)


class PcdFolder(_CloudFolder):
    """A folder of ``.pcd`` scans."""

    name = "pcd"
    suffix = ".pcd"

    def _read(self, path: Path) -> np.ndarray:
        return read_pcd(path)
