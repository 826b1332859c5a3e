"""Per-camera results kept on disk, keyed by a hash of everything the result depends on.

The key of a camera (``camera_key``) hashes the contents of its input files (its tracks,
video or image, the site's reference tracks), its site-file entry, the reference entries,
the settings (``SyncConfig``, detector, strict) and roadsync's own source code, so that a
rerun reuses a result only where recomputing it would give the same one. Results are
pickled (``CameraOutcome`` holds numpy arrays): a cache folder is trusted like the code.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import pickle
import tempfile
from functools import lru_cache
from pathlib import Path

from roadsync.io.site import CameraEntry, Site
from roadsync.sync.common import CameraOutcome
from roadsync.sync.config import SyncConfig

__all__ = ["ResultCache", "camera_key", "file_digest"]

log = logging.getLogger(__name__)

_CHUNK = 1 << 20


@lru_cache(maxsize=4096)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of a file's contents ("missing" when it cannot be read: the camera then
    fails, and that failure is what gets cached). Memoised per (path, size, mtime)."""
    try:
        st = path.stat()
        return _digest(str(path), st.st_size, st.st_mtime_ns)
    except OSError:
        return "missing"


@lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of roadsync's Python sources: a changed method never reuses old results."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def camera_key(
    site: Site, entry: CameraEntry, cfg: SyncConfig, detector: str | None, strict: bool
) -> str:
    """The cache key of one camera's result (hex SHA-256)."""
    inputs = {
        key: (str(site.path(rel)), file_digest(site.path(rel)))
        for key in ("tracks", "video", "image")
        if (rel := getattr(entry, key)) is not None
    }
    refs = [
        (r.id, str(site.path(r.tracks)), file_digest(site.path(r.tracks))) for r in site.reference
    ]
    payload = {
        "code": code_digest(),
        "camera": entry.model_dump(mode="json"),
        "inputs": inputs,
        "reference": refs,
        "config": dataclasses.asdict(cfg),
        "detector": (detector, file_digest(Path(detector)) if detector else None),
        "strict": strict,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class ResultCache:
    """A folder of ``<key>.pkl`` files, each one camera's ``CameraOutcome``."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def _path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.pkl"

    def get(self, key: str) -> CameraOutcome | None:
        """The stored outcome, or None (absent, or unreadable: then recomputed)."""
        path = self._path(key)
        try:
            with open(path, "rb") as f:
                value = pickle.load(f)
        except FileNotFoundError:
            return None
        except Exception as exc:  # a torn or foreign file: recompute
            log.warning("cache entry %s unreadable (%s); recomputing", path, exc)
            return None
        return value if isinstance(value, CameraOutcome) else None

    def put(self, key: str, outcome: CameraOutcome) -> None:
        """Store an outcome through a temporary file and a rename (never half a file)."""
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                pickle.dump(outcome, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def __contains__(self, key: str) -> bool:
        return self._path(key).is_file()
