"""Arrays kept under the data folder, named by the SHA-256 of their content (never by a user's file name)."""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from planner.terrain import TerrainMap

STALE_TEMPORARY_S = 3600.0
"""A temporary file untouched for an hour belongs to no request in progress (uploads stream continuously)."""


class ContentStore:
    """``<data_dir>/<kind>/<sha256>.<ext>`` files, written atomically."""

    def __init__(self, data_dir: Path) -> None:
        self.root = Path(data_dir)

    def path(self, kind: str, digest: str, ext: str) -> Path:
        if not all(c in "0123456789abcdef" for c in digest) or len(digest) != 64:
            raise ValueError(f"not a content hash: {digest!r}")
        return self.root / kind / f"{digest}.{ext}"

    def _adopt(self, tmp: Path, kind: str, ext: str) -> str:
        digest = _sha256(tmp)
        final = self.path(kind, digest, ext)
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, final)
        return digest

    def remove_stale_temporaries(self, older_than_s: float = STALE_TEMPORARY_S) -> int:
        """Remove what a crashed process left: half-written files (``.incoming-*``, ``.upload-*``, ``.*.tmp``)
        not touched for ``older_than_s``; younger ones may belong to another worker's request in progress."""
        if not self.root.is_dir():
            return 0
        cutoff = time.time() - older_than_s
        removed = 0
        for pattern in (".incoming-*", ".upload-*", ".*.tmp"):
            for path in self.root.glob(f"*/{pattern}"):
                try:
                    if path.is_file() and path.stat().st_mtime < cutoff:
                        path.unlink()
                        removed += 1
                except FileNotFoundError:  # another worker removed it first
                    continue
        return removed

    def _tmp(self, kind: str) -> Path:
        folder = self.root / kind
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=folder, prefix=".incoming-")
        os.close(fd)
        return Path(name)

    def put_map(self, terrain: TerrainMap) -> str:
        tmp = self._tmp("maps")
        try:
            terrain.save(tmp)
            return self._adopt(tmp, "maps", "npz")
        finally:
            tmp.unlink(missing_ok=True)

    def get_map(self, digest: str) -> TerrainMap:
        return TerrainMap.load(self.path("maps", digest, "npz"))

    def put_array(self, kind: str, array: np.ndarray) -> str:
        tmp = self._tmp(kind)
        try:
            with tmp.open("wb") as fh:
                np.save(fh, array, allow_pickle=False)
            return self._adopt(tmp, kind, "npy")
        finally:
            tmp.unlink(missing_ok=True)

    def get_array(self, kind: str, digest: str) -> np.ndarray:
        return np.load(self.path(kind, digest, "npy"), allow_pickle=False)

    def put_arrays(self, kind: str, arrays: dict[str, np.ndarray]) -> str:
        tmp = self._tmp(kind)
        try:
            with tmp.open("wb") as fh:
                np.savez_compressed(fh, **arrays)
            return self._adopt(tmp, kind, "npz")
        finally:
            tmp.unlink(missing_ok=True)

    def get_arrays(self, kind: str, digest: str) -> dict[str, np.ndarray]:
        with np.load(self.path(kind, digest, "npz"), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}

    def remove_except(self, keep: set[tuple[str, str]]) -> int:
        """Remove every stored file of the known kinds whose ``(kind, hash)`` is not in ``keep``."""
        removed = 0
        for kind in ("maps", "clouds", "cost_to_go"):
            for path in (self.root / kind).glob("*.np[yz]"):
                if (kind, path.stem) not in keep:
                    path.unlink(missing_ok=True)
                    removed += 1
        return removed


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
