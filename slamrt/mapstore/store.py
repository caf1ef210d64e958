"""The map store: an atlas saved as a folder of checked array files and a versioned manifest.

Layout of a store folder::

    manifest.json          format, version, dimension, sensor, counts, a sha256 per file, and
                           whether the save was flushed to disk
    gen-000007/            the files of the checkpoint the manifest points at
        nodes_pose.npy ... one .npy per array (numpy.save, allow_pickle=False)
        config.toml        the run's configuration text (when given)
        trace.jsonl        the run's trace (when given)
    points/<key>.npy       each local map's points, named by content, shared by checkpoints

A save writes a whole new generation folder and the point files that are new (each file
atomically), then replaces ``manifest.json`` atomically, then deletes older generations and
point files no longer listed. A crash at any moment therefore
leaves a manifest whose files all exist and match their hashes: the previous checkpoint or the
new one. A flushed save (``fsync``) also has every file it names on disk before the manifest
names them, the point files it reuses from an unflushed checkpoint included; the manifest says
whether its save was flushed (``flushed``). Loading verifies every hash before it parses a
file, and never unpickles.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamrt import __version__
from slamrt.atlas import Atlas
from slamrt.errors import MapStoreError
from slamrt.mapstore.codec import ARRAY_SHAPES, decode, encode
from slamrt.mapstore.files import (
    TEMP_PREFIX,
    fsync_dir,
    fsync_file,
    inside,
    iter_file,
    read_checked,
    write_atomic,
)
from slamrt.mapstore.manifest import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    UnreadableFormatError,
    check_compatible,
    read_manifest,
)
from slamrt.mapstore.points import (
    POINTS_DIR,
    load_npy,
    npy_bytes,
    read_points,
    remove_unreferenced,
    write_points,
)

_GEN = re.compile(r"^gen-(\d{6,})$")


def _gen_name(generation: int) -> str:
    return f"gen-{generation:06d}"


class MapStore:
    """A folder holding one saved atlas (the latest checkpoint of a run).

    Args:
        folder: the store's folder; created by the first :meth:`save`.
        fsync: flush files and folders to disk on save (on by default). Without it a save is
            still atomic (write, then rename: a killed process leaves the previous checkpoint or
            the new one), but a power loss may lose it; the ``folder`` map store saves mid-run
            checkpoints so and flushes its final save
            (:class:`~slamrt.mapstore.settings.StoreDurability`).
    """

    def __init__(self, folder: str | Path, *, fsync: bool = True) -> None:
        self.folder = Path(folder)
        self.fsync = fsync

    @property
    def manifest_path(self) -> Path:
        """Where the manifest is."""
        return self.folder / MANIFEST

    def exists(self) -> bool:
        """Whether the folder has a manifest (it may still fail to load)."""
        return self.manifest_path.is_file()

    # -- saving ---------------------------------------------------------------------------------

    def save(
        self,
        atlas: Atlas,
        *,
        config_text: str | None = None,
        trace_path: str | Path | None = None,
    ) -> dict[str, Any]:
        """Save ``atlas`` (with the config text and a copy of the trace file) as a new checkpoint.

        Returns:
            The manifest written.

        Raises:
            MapStoreError: a file could not be written (disk full, file-size limit, ...); the
                message names the file and the checkpoint that stays loadable.
        """
        try:
            return self._save(atlas, config_text, trace_path)
        except OSError as exc:
            error = MapStoreError(
                f"cannot write the atlas: {exc.strerror or exc}", path=exc.filename or self.folder
            )
            raise self._with_loadable(error) from exc
        except MapStoreError as exc:
            raise self._with_loadable(exc) from exc

    def _with_loadable(self, exc: MapStoreError) -> MapStoreError:
        """``exc`` with a note on the checkpoint the folder still holds (the last good one)."""
        return MapStoreError(f"{exc.message}; {self.loadable_note()}", path=exc.path, line=exc.line)

    def loadable_note(self) -> str:
        """Which checkpoint of this folder loads (the manifest's), said for an error message."""
        try:
            generation = read_manifest(self.manifest_path).get("generation")
        except MapStoreError:
            generation = None
        if isinstance(generation, int):
            return (
                f"the atlas in {self.folder} keeps checkpoint {_gen_name(generation)}, which loads"
            )
        return f"no checkpoint of the atlas was saved in {self.folder}"

    def _save(
        self, atlas: Atlas, config_text: str | None, trace_path: str | Path | None
    ) -> dict[str, Any]:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MapStoreError(f"cannot create the atlas folder: {exc}", path=self.folder) from exc
        previous, previous_flushed = self._previous_points()
        generation = max(self._generations(), default=0) + 1
        gen_dir = self.folder / _gen_name(generation)
        gen_dir.mkdir()
        arrays, points, meta = encode(atlas)
        point_files = write_points(self.folder, points, previous, fsync=self.fsync)
        if self.fsync and not previous_flushed:
            # point files an unflushed checkpoint wrote and this save reuses: flushed too
            reused = {e.get("path") for e in previous if isinstance(e, dict)}
            for entry in point_files:
                if entry["path"] in reused:
                    fsync_file(self.folder / entry["path"])
        files: dict[str, dict[str, Any]] = {}

        def put(key: str, name: str, chunks: Any) -> None:
            path = gen_dir / name
            digest = write_atomic(path, chunks, fsync=self.fsync)
            files[key] = {"path": f"{gen_dir.name}/{name}", "sha256": digest}
            files[key]["bytes"] = path.stat().st_size

        for name, array in arrays.items():
            put(name, f"{name}.npy", npy_bytes(array))
        if config_text is not None:
            put("config", "config.toml", config_text.encode("utf-8"))
        if trace_path is not None and Path(trace_path).is_file():
            put("trace", "trace.jsonl", iter_file(Path(trace_path)))
        if self.fsync:
            fsync_dir(gen_dir)
            fsync_dir(self.folder)
        manifest = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "slamrt_version": __version__,
            "saved_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "generation": generation,
            "dimension": int(atlas.dimension),
            "sensor": atlas.sensor,
            "counts": atlas.counts(),
            **meta,
            "files": files,
            "points": point_files,
            "flushed": self.fsync,
        }
        text = json.dumps(manifest, indent=2, sort_keys=False) + "\n"
        write_atomic(self.manifest_path, text.encode("utf-8"), fsync=self.fsync)
        if self.fsync:
            fsync_dir(self.folder)
        self._remove_stale(keep=gen_dir.name)
        remove_unreferenced(self.folder, point_files)
        return manifest

    def _previous_points(self) -> tuple[list[Any], bool]:
        """The point files of the checkpoint being replaced, and whether that checkpoint was
        flushed to disk (``flushed`` in its manifest; not known = not flushed); refuses to
        overwrite what is not an atlas this slamrt wrote (another tool's manifest, a newer
        format)."""
        try:
            manifest = read_manifest(self.manifest_path)
        except MapStoreError as exc:
            if not self.manifest_path.exists():
                return [], True
            if isinstance(exc, UnreadableFormatError):
                raise MapStoreError(
                    f"will not overwrite {MANIFEST}: {exc.message}", path=self.manifest_path
                ) from exc
            return [], True  # a damaged manifest of ours: the new checkpoint replaces it
        return list(manifest.get("points", [])), manifest.get("flushed") is True

    def _generations(self) -> list[int]:
        if not self.folder.is_dir():
            return []
        found = (_GEN.match(p.name) for p in self.folder.iterdir())
        return [int(m.group(1)) for m in found if m]

    def _remove_stale(self, keep: str) -> None:
        """Delete older generations and temp files left by interrupted writes."""
        for path in self.folder.iterdir():
            if _GEN.match(path.name) and path.name != keep and path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            elif path.name.startswith(TEMP_PREFIX):
                path.unlink(missing_ok=True)

    # -- loading --------------------------------------------------------------------------------

    def manifest(self) -> dict[str, Any]:
        """Read and check the manifest (see :func:`read_manifest`); hashes are not checked."""
        return read_manifest(self.manifest_path)

    def load(self, *, dimension: int | None = None, sensor: str | None = None) -> Atlas:
        """Load the atlas, verifying every file; optionally require a dimension and sensor.

        Args:
            dimension: if given, refuse an atlas of another dimension (multi-session use).
            sensor: if given and both are known, refuse an atlas built by another sensor type.

        Raises:
            MapStoreError: the store is missing, truncated, tampered with, of a newer format,
                or incompatible with ``dimension`` / ``sensor``.
        """
        for attempt in range(3):
            manifest = self.manifest()
            try:
                return self._load(manifest, dimension, sensor)
            except MapStoreError:
                # A writer may have replaced the manifest and removed our generation meanwhile.
                if attempt == 2 or self._generation_now() == manifest.get("generation"):
                    raise
        raise AssertionError("unreachable")

    def _generation_now(self) -> Any:
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8")).get("generation")
        except (OSError, ValueError, AttributeError, RecursionError):
            return None

    def _load(self, manifest: dict[str, Any], dimension: int | None, sensor: str | None) -> Atlas:
        check_compatible(manifest, dimension=dimension, sensor=sensor, path=self.manifest_path)
        files = manifest["files"]
        arrays: dict[str, np.ndarray] = {}
        where: dict[str, str] = {".": str(self.manifest_path)}
        for name in ARRAY_SHAPES:
            entry = files.get(name)
            if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
                raise MapStoreError(
                    f"{MANIFEST} lists no file for array {name!r}", path=self.manifest_path
                )
            path = inside(self.folder, entry["path"])
            where[name] = str(path)
            data = read_checked(path, str(entry.get("sha256")), label=entry["path"])
            arrays[name] = load_npy(data, label=entry["path"], path=path)
        where["points"] = str(self.folder / POINTS_DIR)
        points = read_points(self.folder, manifest.get("points"), self.manifest_path)
        atlas = decode(
            arrays,
            points,
            manifest,
            dimension=manifest["dimension"],
            sensor=manifest["sensor"],
            where=where,
        )
        recorded = {
            k: manifest["counts"].get(k) for k in ("nodes", "edges", "local_maps", "trajectory")
        }
        actual = {k: atlas.counts()[k] for k in recorded}
        if recorded != actual:
            raise MapStoreError(
                f"{MANIFEST} counts {recorded} but the files hold {actual}", path=self.manifest_path
            )
        return atlas

    def read_text(self, key: str) -> str | None:
        """A stored text file (``"config"`` or ``"trace"``), hash-checked; None if not stored."""
        entry = self.manifest()["files"].get(key)
        if entry is None:
            return None
        path = inside(self.folder, entry["path"])
        data = read_checked(path, str(entry.get("sha256")), label=entry["path"])
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = data[: exc.start].count(b"\n") + 1
            raise MapStoreError(f"{entry['path']} is not UTF-8 text", path=path, line=line) from exc


def save_atlas(atlas: Atlas, folder: str | Path, **kwargs: Any) -> dict[str, Any]:
    """Save ``atlas`` in ``folder`` (see :meth:`MapStore.save`); returns the manifest."""
    return MapStore(folder).save(atlas, **kwargs)


def load_atlas(
    folder: str | Path, *, dimension: int | None = None, sensor: str | None = None
) -> Atlas:
    """Load the atlas saved in ``folder`` (see :meth:`MapStore.load`)."""
    return MapStore(folder).load(dimension=dimension, sensor=sensor)
