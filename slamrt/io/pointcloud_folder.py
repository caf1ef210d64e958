"""Folders of PLY or PCD point clouds, one scan per file in name order (our own small readers).

PLY: ``ascii``, ``binary_little_endian`` and ``binary_big_endian``; the ``vertex`` element's
``x y z`` (any numeric type) are read, other properties and elements are passed over (a list
property before or inside ``vertex`` cannot be skipped in binary files and is an error).
PCD (v0.5 to v0.7): ``DATA ascii``, ``binary`` and ``binary_compressed`` (LZF, decoded by
pypcd4) with fields ``x y z`` of any ``SIZE/TYPE/COUNT``. Points stay as stored (NaN
included: the preprocessor removes them). Times come from ``times.txt`` in the folder, else
``index * period``. A path to a single file is a one-scan sequence.

Only regular files of at most ``MAX_CLOUD_BYTES`` are read, and every count a header declares
is checked against the bytes the file holds before anything is allocated from it.
A file that cannot be read is reported in ``skipped`` (file, and header line when known) and
left out; ``strict=True`` raises the DataError instead.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
import pydantic

from slamrt.errors import DataError
from slamrt.io.limits import regular_size
from slamrt.io.sources import DataSourceBase, SourceParams
from slamrt.measurement import Measurement

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_BYTE_ORDERS = {"binary_little_endian": "<", "binary_big_endian": ">"}
_PLY_FORMATS = ("ascii", *_PLY_BYTE_ORDERS)
#: Largest point-cloud file read (one scan of any lidar is far smaller).
MAX_CLOUD_BYTES = 1 << 30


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
    """The (N, 3) float64 vertex positions of a PLY file.

    Element counts are checked against the bytes after the header before anything is read or
    allocated: a binary element needs ``count * record size`` bytes, an ASCII row at least two
    bytes per property (a digit and a separator).
    """
    size = regular_size(path, error=DataError, what="PLY file", limit=MAX_CLOUD_BYTES)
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
            elif w[0] == "element" and len(w) == 3 and w[2].isascii() and w[2].isdigit():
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
        if len(set(props)) != len(props):
            raise DataError("PLY vertex repeats a property", path=path, line=vertex.line)
        before = elements[: names.index("vertex")]
        remaining = size - f.tell()
        if fmt == "ascii":
            _check_declared(
                path,
                [(el, 2 * max(len(el.properties), 1)) for el in [*before, vertex]],
                remaining,
                "ASCII rows of at least 2 bytes per property",
                slack=1,  # the last newline is optional
            )
            skip = sum(el.count for el in before)
            for _ in range(skip):
                f.readline()
            cols = [props.index(c) for c in "xyz"]
            try:
                data = np.loadtxt(f, max_rows=vertex.count, usecols=cols, ndmin=2, dtype=np.float64)
            except (ValueError, IndexError) as e:
                raise DataError(f"bad ASCII vertex data ({e})", path=path) from e
        else:
            order = _PLY_BYTE_ORDERS[fmt]
            for el in [*before, vertex]:
                if any(t == "list" for _, t in el.properties):
                    msg = f"binary PLY: list property in element '{el.name}' before the vertices"
                    raise DataError(msg, path=path, line=el.line)
                if len({p for p, _ in el.properties}) != len(el.properties):
                    raise DataError(
                        f"PLY element '{el.name}' repeats a property", path=path, line=el.line
                    )
            dtypes = [np.dtype([(p, order + t) for p, t in el.properties]) for el in before]
            dtype = np.dtype([(p, order + t) for p, t in vertex.properties])
            _check_declared(
                path,
                [
                    (el, d.itemsize)
                    for el, d in zip([*before, vertex], [*dtypes, dtype], strict=True)
                ],
                remaining,
                "binary records",
            )
            f.seek(sum(d.itemsize * el.count for d, el in zip(dtypes, before, strict=True)), 1)
            nbytes = dtype.itemsize * vertex.count
            raw = f.read(nbytes)
            if len(raw) < nbytes:
                msg = f"file ends early: {vertex.count} vertices need {nbytes} B"
                raise DataError(msg, path=path)
            rec = np.frombuffer(raw, dtype=dtype)
            data = np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)
    if len(data) != vertex.count:
        raise DataError(f"{len(data)} vertices found, header says {vertex.count}", path=path)
    return data.reshape(-1, 3)


def _check_declared(
    path: Path, rows: list[tuple[_PlyElement, int]], remaining: int, what: str, slack: int = 0
) -> None:
    """Refuse element counts that need more bytes than the file holds after its header."""
    need = 0
    for el, row_bytes in rows:
        need += el.count * row_bytes
        if need > remaining + slack:
            raise DataError(
                f"file ends early: element '{el.name}' declares {el.count} rows, but the "
                f"{remaining} bytes after the header cannot hold them ({what})",
                path=path,
                line=el.line,
            )


_PCD_KINDS = {"F": ("f", (2, 4, 8)), "I": ("i", (1, 2, 4, 8)), "U": ("u", (1, 2, 4, 8))}
#: LZF output can be at most ~88 times its input (a 3-byte back-reference copies <= 264 bytes).
_LZF_MAX_RATIO = 100


def read_pcd(path: Path) -> np.ndarray:
    """The (N, 3) float64 x y z of a PCD file (``binary_compressed`` decoded by pypcd4).

    ``POINTS`` and the field sizes are checked against the bytes after the header before
    anything is read or allocated.
    """
    size = regular_size(path, error=DataError, what="PCD file", limit=MAX_CLOUD_BYTES)
    with open(path, "rb") as f:
        header = _header(f, path, "DATA")
        fields: dict[str, list[str]] = {}
        lines: dict[str, int] = {}
        for lineno, w in header:
            if w and not w[0].startswith("#"):
                fields[w[0]] = w[1:]
                lines[w[0]] = lineno
        names = fields.get("FIELDS", [])
        n = len(names)
        sizes = fields.get("SIZE", [])
        types = fields.get("TYPE", [])
        counts = fields.get("COUNT", ["1"] * n)
        if not {"x", "y", "z"} <= set(names):
            raise DataError("PCD needs FIELDS x y z", path=path, line=lines.get("FIELDS"))
        if len(set(names)) != n:
            raise DataError("PCD FIELDS repeats a name", path=path, line=lines.get("FIELDS"))
        if not (len(sizes) == len(types) == len(counts) == n):
            raise DataError("PCD FIELDS, SIZE, TYPE and COUNT lengths differ", path=path)
        raw_points = (fields.get("POINTS") or ["0"])[0]
        if not (raw_points.isascii() and raw_points.isdigit()):
            raise DataError(
                f"PCD POINTS must be a non-negative integer, not {raw_points!r}",
                path=path,
                line=lines.get("POINTS"),
            )
        points = int(raw_points)
        mode = fields["DATA"][0] if fields["DATA"] else ""
        cols, dtype_fields, record = [], [], 0
        for k, (name, sz, typ, count) in enumerate(zip(names, sizes, types, counts, strict=True)):
            ok = typ in _PCD_KINDS and sz.isascii() and sz.isdigit()
            ok = ok and int(sz) in _PCD_KINDS[typ][1] and count.isascii() and count.isdigit()
            if not ok or int(count) < 1 or int(count) > size:
                raise DataError(
                    f"PCD field {name!r}: bad TYPE/SIZE/COUNT ({typ} {sz} {count})",
                    path=path,
                    line=lines.get("SIZE"),
                )
            dtype_fields.append((f"f{k}_{name}", f"<{_PCD_KINDS[typ][0]}{sz}", (int(count),)))
            cols.append(int(count))
            record += int(sz) * int(count)
        remaining = size - f.tell()
        min_bytes = {"ascii": 2 * sum(cols), "binary": record}.get(mode, 0)
        if points * min_bytes > remaining + (mode == "ascii"):  # last newline optional
            raise DataError(
                f"file ends early: POINTS {points} needs at least {points * min_bytes} bytes "
                f"of {mode} data, the file holds {remaining} after its header",
                path=path,
                line=lines.get("POINTS"),
            )
        if mode == "ascii":
            starts = np.cumsum([0, *cols])
            use = [int(starts[names.index(c)]) for c in "xyz"]
            try:
                data = np.loadtxt(f, usecols=use, ndmin=2, dtype=np.float64, max_rows=points)
            except (ValueError, IndexError) as e:
                raise DataError(f"bad ASCII point data ({e})", path=path) from e
            if points == 0:
                data = np.zeros((0, 3))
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
            data = _read_compressed(path, f, points, record, remaining, lines.get("DATA"))
        else:
            raise DataError(
                f"unknown PCD DATA {mode!r} (ascii, binary or binary_compressed expected)",
                path=path,
                line=lines.get("DATA"),
            )
    if len(data) != points:
        raise DataError(f"{len(data)} points found, header says {points}", path=path)
    return data.reshape(-1, 3)


def _read_compressed(
    path: Path, f: IO[bytes], points: int, record: int, remaining: int, line: int | None
) -> np.ndarray:
    """Decode ``DATA binary_compressed`` with pypcd4, after checking its two size words."""
    if points == 0:
        return np.zeros((0, 3))
    sizes = f.read(8)
    if len(sizes) < 8:
        raise DataError("binary_compressed data ends before its sizes", path=path, line=line)
    compressed, uncompressed = struct.unpack("<II", sizes)
    problem = None
    if compressed > remaining - 8:
        problem = f"compressed size {compressed} B exceeds the {remaining - 8} B in the file"
    elif uncompressed != points * record:
        problem = f"uncompressed size {uncompressed} B, but POINTS x record = {points * record} B"
    elif uncompressed > _LZF_MAX_RATIO * compressed:
        problem = f"{compressed} B of LZF cannot expand to {uncompressed} B"
    if problem is not None:
        raise DataError(f"bad binary_compressed data: {problem}", path=path, line=line)
    try:
        from pypcd4 import PointCloud
    except ImportError as exc:
        raise DataError(
            "reading binary_compressed PCD needs pypcd4 (pip install pypcd4)", path=path
        ) from exc
    f.seek(0)
    try:
        cloud = PointCloud.from_fileobj(f)  # type: ignore[arg-type]
        columns = [np.asarray(cloud.pc_data[c], dtype=np.float64) for c in "xyz"]
        data = np.stack([col.reshape(len(col), -1)[:, 0] for col in columns], axis=1)
    except (ValueError, RuntimeError, TypeError, KeyError, IndexError, struct.error) as exc:
        raise DataError(f"cannot decode binary_compressed data ({exc})", path=path) from exc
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
        if times is not None and times.exists():
            regular_size(times, error=DataError, what="times.txt", limit=MAX_CLOUD_BYTES)
            try:
                self.times = np.loadtxt(times, ndmin=1, dtype=float)
            except ValueError as e:
                raise DataError(f"times.txt must hold one number per line ({e})", path=times) from e
            if self.times.ndim != 1 or len(self.times) != len(self.files):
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
