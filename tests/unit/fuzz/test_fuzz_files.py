"""Data files as hostile input: fuzzed PLY and PCD headers and bodies, KITTI ``.bin`` sizes,
g2o lines and mutated saved atlases.

Each file is read in a subprocess (``files_worker.py``) whose address space is capped at what
it uses after its imports plus ``MEMORY_MB``, with a timeout: an allocation from a header
shows as a crash (MemoryError), a hang as a timeout. Every case must read cleanly or raise a
``SlamrtError`` whose message names the file (or the atlas folder's file); never another
exception. The default suite runs ``CASES`` cases per kind (a few seconds); ``-m slow`` runs
``SLOW_CASES``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import random
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from slamrt.mapstore import MANIFEST, save_atlas
from tests.unit.mapstore.test_mapstore import random_atlas

WORKER = Path(__file__).with_name("files_worker.py")
CASES = 15
SLOW_CASES = 400
#: Address space allowed to the worker beyond its imports; every file here is under 1 MB.
MEMORY_MB = 512
#: Seconds for a whole batch; the default batch reads in a few seconds.
TIMEOUT_S = 240

HUGE = ["99999999999", "16000000000000000000", str(2**63), str(2**64 + 7), "1" + "0" * 40]
ODD = ["-1", "-99999999999", "0", "1e3", "0x10", "nan", "inf", "", "abc", "\u0663", "1.5"]


def _count(rng: random.Random, small: int = 5) -> str:
    roll = rng.random()
    if roll < 0.5:
        return str(rng.randint(0, small))
    return rng.choice(HUGE if roll < 0.75 else ODD)


def _body(rng: random.Random) -> bytes:
    kind = rng.random()
    n = rng.choice([0, 1, 7, 12, 16, 24, 100, 1000])
    if kind < 0.4:
        return bytes(rng.getrandbits(8) for _ in range(n))
    if kind < 0.7:
        values = rng.choices([1.0, -2.5, float("nan"), float("inf"), 1e38, 0.0], k=max(n // 4, 1))
        return struct.pack(f"<{len(values)}f", *values)
    rows = [" ".join(rng.choice(["1", "2.5", "-3", "nan", "x", "1e999"]) for _ in range(3))]
    return ("\n".join(rows * rng.randint(0, 20)) + rng.choice(["", "\n"])).encode()


def gen_ply(rng: random.Random, folder: Path, k: int) -> Path:
    types = ["float", "double", "uchar", "int", "short", "float32"]
    if rng.random() < 0.2:
        types.append("bogus")
    lines = ["ply", "format " + rng.choice(["ascii", "binary_little_endian", "binary_big_endian",
                                            "binary_little_endian", "xml"]) + " 1.0"]  # fmt: skip
    for name in rng.sample(["camera", "vertex", "face"], rng.randint(1, 3)):
        lines.append(f"element {name} {_count(rng)}")
        props = ["x", "y", "z"] if rng.random() < 0.8 else rng.choices("xyzw", k=3)
        for p in props + rng.sample(["red", "i"], rng.randint(0, 2)):
            lines.append(f"property {rng.choice(types)} {p}")
        if rng.random() < 0.1:
            lines.append("property list uchar int vertex_indices")
    if rng.random() < 0.1:
        lines.insert(rng.randint(1, len(lines)), rng.choice(["comment é", "\x00\xff", "element"]))
    if rng.random() > 0.05:
        lines.append("end_header")
    path = folder / f"c{k}.ply"
    path.write_bytes("\n".join(lines).encode("utf-8", "replace") + b"\n" + _body(rng))
    return path


def gen_pcd(rng: random.Random, folder: Path, k: int) -> Path:
    names = ["x", "y", "z"] + rng.sample(["intensity", "rgb", "t"], rng.randint(0, 2))
    if rng.random() < 0.1:
        names = rng.choices(["x", "y", "q"], k=3)
    valid = rng.random() < 0.7  # a well-formed field list: the body and counts get tested
    size = [rng.choice(["4", "8"] if valid else ["4", "1", "3", "0", "99999999999", "-4"])
            for _ in names]  # fmt: skip
    typ = [rng.choice(["F"] if valid else ["F", "I", "U", "X"]) for _ in names]
    count = [rng.choice(["1", "1", "2"] if valid else ["1", "0", "99999999999"]) for _ in names]
    points = _count(rng, 8)
    mode = rng.choice(["ascii", "binary", "binary_compressed", "binary_compressed", "lzma"])
    head = (
        f"VERSION 0.7\nFIELDS {' '.join(names)}\nSIZE {' '.join(size)}\nTYPE {' '.join(typ)}\n"
        f"COUNT {' '.join(count)}\nWIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {points}\nDATA {mode}\n"
    ).encode()
    body = _body(rng)
    if valid and points.isdigit() and int(points) < 100 and rng.random() < 0.5:
        record = sum(int(a) * int(b) for a, b in zip(size, count, strict=True))
        body = bytes(rng.getrandbits(8) for _ in range(record * int(points)))
        if mode == "ascii":
            row = " ".join("1.5" for _ in range(sum(int(c) for c in count)))
            body = "\n".join([row] * int(points)).encode()
    if mode == "binary_compressed" and rng.random() < 0.7:
        sizes = [rng.choice([0, 8, 24, 100, 2**31, 2**32 - 1]) for _ in range(2)]
        body = struct.pack("<II", *sizes) + body
    path = folder / f"c{k}.pcd"
    path.write_bytes(head + body)
    return path


def gen_kitti(rng: random.Random, folder: Path, k: int) -> Path:
    seq = folder / f"seq{k}" / "velodyne"
    seq.mkdir(parents=True)
    for i in range(rng.randint(1, 3)):
        size = rng.choice([0, 16, 20, 32, 160, 1000, 1024])
        values = np.frombuffer(bytes(rng.getrandbits(8) for _ in range(size)), dtype=np.uint8)
        (seq / f"{i:06d}.bin").write_bytes(values.tobytes())
    if rng.random() < 0.3:
        text = rng.choice(["0\n0.1\n0.2\n", "nan\n", "x\n", "0 1\n2 3\n", ""])
        (seq.parent / "times.txt").write_text(text)
    return seq.parent


def gen_g2o(rng: random.Random, folder: Path, k: int) -> Path:
    tags = ["VERTEX_SE2", "EDGE_SE2", "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT", "FIX", "BOGUS", "#"]
    tokens = ["0", "1", "2", "-1", "0.5", "1e308", "nan", "inf", "-inf", "1e-320", "x", *HUGE]
    lines = []
    for _ in range(rng.randint(1, 12)):
        tag = rng.choice(tags)
        n = rng.choice([1, 3, 4, 9, 12, 30])
        lines.append(" ".join([tag, *rng.choices(tokens, k=n)]))
    text = "\n".join(lines) + "\n"
    encoding = rng.choice(["utf-8"] * 6 + ["utf-16", "latin-1", "bytes"])
    data = text.encode("utf-8") if encoding == "bytes" else text.encode(encoding, "replace")
    if encoding == "bytes":
        data += bytes(rng.getrandbits(8) for _ in range(20))
    path = folder / f"c{k}.g2o"
    path.write_bytes(data)
    return path


def _rehash(folder: Path, manifest: dict, rel: str) -> None:
    digest = hashlib.sha256((folder / rel).read_bytes()).hexdigest()
    files = manifest.get("files")
    points = manifest.get("points")
    entries = [*(files.values() if isinstance(files, dict) else [])]
    entries += points if isinstance(points, list) else []
    for entry in entries:
        if isinstance(entry, dict) and entry.get("path") == rel:
            entry["sha256"] = digest


def gen_atlas(rng: random.Random, folder: Path, k: int) -> Path:
    store = folder / f"atlas{k}"
    save_atlas(random_atlas(rng.randint(0, 5), dimension=rng.choice([2, 3]), seed=k), store)
    manifest = json.loads((store / MANIFEST).read_text())
    changed: set[str] = set()
    for _ in range(rng.randint(1, 3)):
        roll = rng.random()
        if roll < 0.3:  # a manifest field
            key = rng.choice(["current_map", "dimension", "sensor", "counts", "files", "points",
                              "edge_kinds", "states", "format_version", "generation"])  # fmt: skip
            value = rng.choice([None, -1, 12345, 2**70, "x", [], {}, [[[]]], 1.5, True])
            if rng.random() < 0.2:
                manifest.pop(key, None)
            else:
                manifest[key] = value
            continue
        files = manifest.get("files")
        if not isinstance(files, dict) or not files:
            continue
        entry = files[rng.choice(sorted(files))]
        if not isinstance(entry, dict) or not str(entry.get("path", "")).endswith(".npy"):
            continue
        if entry["path"] in changed:  # its header may declare a huge shape now
            continue
        changed.add(entry["path"])
        path = store / entry["path"]
        array = np.load(path)
        if roll < 0.5:  # an npy header declaring another shape
            buffer = io.BytesIO()
            shape = rng.choice([(10**12, 4, 4), (2**40,), (0,), (3, 3), (-1,)])
            header = {"descr": array.dtype.str, "fortran_order": False, "shape": shape}
            try:
                np.lib.format.write_array_header_1_0(buffer, header)
            except ValueError:
                continue
            path.write_bytes(buffer.getvalue() + array.tobytes()[: rng.choice([0, 16, 10**6])])
        elif array.size:  # a value: NaN, inf, a huge or negative id
            flat = array.reshape(-1)
            spot = rng.randrange(flat.size)
            if array.dtype.kind == "f":
                flat[spot] = rng.choice([np.nan, np.inf, -np.inf, 1e308, 2.0])
            else:
                info = np.iinfo(array.dtype)
                flat[spot] = rng.choice([-1, info.max, info.min, min(12345, info.max), 0])
            np.save(path, array)
        if rng.random() < 0.9:
            _rehash(store, manifest, entry["path"])
    text = json.dumps(manifest)
    if rng.random() < 0.05:
        text = "[" * rng.choice([50, 200_000]) + text
    (store / MANIFEST).write_text(text)
    return store


GENERATORS: dict[str, Callable[[random.Random, Path, int], Path]] = {
    "ply": gen_ply,
    "pcd": gen_pcd,
    "kitti": gen_kitti,
    "g2o": gen_g2o,
    "atlas": gen_atlas,
}


def _run(tmp_path: Path, cases: int, seed: int) -> list[str]:
    """Generate ``cases`` inputs per kind, read them in the worker; the problems found."""
    rng = random.Random(seed)
    job = []
    for kind, generate in GENERATORS.items():
        folder = tmp_path / kind
        folder.mkdir()
        for k in range(cases):
            job.append({"id": f"{kind}-{k}", "kind": kind, "path": str(generate(rng, folder, k))})
    job_file = tmp_path / "job.json"
    job_file.write_text(json.dumps({"memory_mb": MEMORY_MB, "cases": job}))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(WORKER), str(job_file)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=env,
        cwd=Path(__file__).parents[3],
    )
    records = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    outcomes = {r["id"]: r for r in records if "outcome" in r}
    paths = {c["id"]: c["path"] for c in job}
    problems = []
    for case in job:
        record = outcomes.get(case["id"])
        if record is None:
            problems.append(f"{case['id']}: no outcome (the worker died: {done.stderr[-500:]})")
            break
        if record["outcome"] == "crash":
            problems.append(f"{case['id']} ({paths[case['id']]}): {record['message']}")
        elif record["outcome"] == "error" and Path(paths[case["id"]]).name not in record["message"]:
            problems.append(f"{case['id']}: the error does not name the input: {record['message']}")
    return problems


def test_fuzzed_files_are_read_or_refused_naming_the_file(tmp_path: Path) -> None:
    problems = _run(tmp_path, CASES, seed=23)
    assert not problems, "\n".join(problems[:10])


@pytest.mark.slow
def test_fuzzed_files_large_budget(tmp_path: Path) -> None:
    problems = _run(tmp_path, SLOW_CASES, seed=2324)
    assert not problems, "\n".join(problems[:10])
