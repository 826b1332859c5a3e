"""Per-camera results kept on disk, keyed by a hash of everything the result depends on.

The key of a camera (``camera_key``) hashes the contents of its input files (its tracks,
video or image, the site's reference tracks), its site-file entry, the site's own fields
(its name, folder and whole reference entries, but not its other cameras), the settings
(``SyncConfig``, detector, strict) and the code that computes the result (``code_digest``),
so that a rerun reuses a result only where recomputing it would give the same one.
Results are pickled (``CameraOutcome`` holds numpy arrays): a cache folder is trusted like
the code.

The code in the key is found, not listed by hand: the roadsync modules that the worker's
task (``roadsync.city.tasks``) imports, directly or through others, read from their
sources' import statements (those inside functions too, so the lazily imported method
modules are in), with every package ``__init__`` on their way and what those import
(they run in the worker too), and the data files of their packages (the calibration
network's weights); their sources' contents, the versions of the other distributions
they import (numpy, scipy, pandas, ...), Python's version and ``CACHE_FORMAT``. Left out
(``OUTSIDE_THE_KEY``) are only the report, reached through ``write_outputs``, and the
client's side of a city run (this runner, the manifest), reached through
``roadsync/city/__init__``: imported by any other module, they are in. A change to the
report, the CLI, the simulator, the monitor, the exporters or this runner no longer
recomputes every camera; a change to anything the synchronisation runs does. A
hand-bumped version was not chosen: forgetting the bump would reuse a result the new code
no longer gives, which is worse than recomputing. What the closure cannot see is an
import by name at run time (``importlib``): the only one on the camera's path, a
``--detector module:factory``, is hashed through that module's file. The tests check the
closure against the roadsync modules a worker has loaded after synchronising cameras.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib.metadata
import importlib.util
import json
import logging
import os
import pickle
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

from roadsync.io.site import CameraEntry, Site
from roadsync.sync.common import CameraOutcome
from roadsync.sync.config import SyncConfig

__all__ = ["CACHE_FORMAT", "ResultCache", "camera_key", "code_digest", "code_files", "file_digest"]

log = logging.getLogger(__name__)

_CHUNK = 1 << 20
# the layout of a stored entry (a pickled CameraOutcome): bumped when it changes
CACHE_FORMAT = 1
# the module a camera's task runs in, the root of the code in the key
TASK_MODULE = "roadsync.city.tasks"
# modules the worker imports that never compute a camera's outcome, each with the only
# importers through which it stays out of the key (reached from any other module, it is
# in): the report, built by ``sync.pipeline.write_outputs`` from a run already written,
# and the client's side of a city run, imported by ``roadsync/city/__init__``
OUTSIDE_THE_KEY: dict[str, tuple[str, ...]] = {
    "roadsync.report": ("roadsync.sync.pipeline",),
    "roadsync.city.runner": ("roadsync.city",),
    "roadsync.city.manifest": ("roadsync.city",),
}


@lru_cache(maxsize=4096)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of a file's contents ("missing" when it cannot be read: the camera then
    fails, and that failure is what gets cached). Memoised per (path, size, mtime). A
    folder (a video given as its frames) hashes the names and contents of every file in
    it, so a frame edited, added or removed changes the key."""
    try:
        if path.is_dir():
            h = hashlib.sha256(b"folder")
            for sub in sorted(p for p in path.rglob("*") if p.is_file()):
                h.update(f"{sub.relative_to(path).as_posix()}\0{file_digest(sub)}\n".encode())
            return h.hexdigest()
        st = path.stat()
        return _digest(str(path), st.st_size, st.st_mtime_ns)
    except OSError:
        return "missing"


def _module_file(root: Path, name: str) -> Path | None:
    """The source of roadsync module ``name`` (``roadsync.a.b``) under ``root``."""
    parts = name.split(".")[1:]
    base = root.joinpath(*parts)
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


@lru_cache(maxsize=1024)
def _imports(source: bytes, name: str, package: str) -> tuple[frozenset[str], frozenset[str]]:
    """The modules that the source of module ``name`` (of ``package``) imports anywhere
    in it: roadsync's (full names; ``from a import b`` as ``a:b``, b a name or a module
    of a) and the other top-level names. Memoised on the source's bytes."""
    tree = ast.parse(source, filename=name)
    ours: set[str] = set()
    others: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[: len(up) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            mods = [f"{base}:{a.name}" for a in node.names]
        else:
            continue
        for mod in mods:
            top = mod.partition(":")[0].partition(".")[0]
            if top == "roadsync":
                ours.add(mod)
            elif top:
                others.add(top)
    return frozenset(ours), frozenset(others)


def _outside(name: str, importer: str) -> bool:
    """Whether ``importer`` importing ``name`` leaves it out of the key."""
    return any(
        (name == mod or name.startswith(f"{mod}.")) and importer in importers
        for mod, importers in OUTSIDE_THE_KEY.items()
    )


_ROOT = Path(__file__).resolve().parents[1]  # the installed roadsync package's folder


@lru_cache(maxsize=8)
def code_files(
    module: str = TASK_MODULE, root: Path = _ROOT
) -> tuple[tuple[Path, ...], tuple[str, ...]]:
    """What ``module`` runs: roadsync's sources it imports, directly or through others,
    with each package ``__init__`` on the way and what those import in turn (importing
    a.b.c runs a/__init__ and a/b/__init__), but for ``OUTSIDE_THE_KEY``; the data files
    of their packages; the other top-level modules they import. Sorted; over-inclusion
    only costs a recompute. ``root``: the folder of a roadsync package's sources."""
    files: set[Path] = set()
    followed: set[str] = set()
    others: set[str] = set()
    todo = [(module, "")]
    while todo:
        item, importer = todo.pop()
        name, _, attr = item.partition(":")
        if attr and _module_file(root, f"{name}.{attr}") is not None:
            name = f"{name}.{attr}"  # ``from a import b``, b a module
        if name in followed or _outside(name, importer):
            continue
        path = _module_file(root, name)
        if path is None:
            continue
        followed.add(name)
        files.add(path)
        parts = name.split(".")
        todo.extend((".".join(parts[:k]), name) for k in range(1, len(parts)))  # packages
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        ours, theirs = _imports(path.read_bytes(), name, package)
        todo.extend((mod, name) for mod in ours)
        others |= theirs
    for path in list(files):
        if path.name == "__init__.py":  # a package: its data files (network weights)
            files.update(_data_files(path.parent))
    others -= {"__future__", *sys.stdlib_module_names}
    return tuple(sorted(files)), tuple(sorted(others))


def _data_files(package: Path) -> list[Path]:
    """The files of a package that are not Python, in its folders that are not packages
    of their own (a sub-package's are its own)."""
    found: list[Path] = []
    for folder, dirs, names in os.walk(package):
        here = Path(folder)
        dirs[:] = [
            d for d in dirs if d != "__pycache__" and not (here / d / "__init__.py").is_file()
        ]
        found += [here / n for n in names if Path(n).suffix not in (".py", ".pyc", ".pyi")]
    return found


@lru_cache(maxsize=1)
def _distributions() -> dict[str, list[str]]:
    """Top-level module -> distributions (memoised: reading every distribution's list
    of files takes a second or more)."""
    return dict(importlib.metadata.packages_distributions())


def _versions(modules: tuple[str, ...]) -> dict[str, str | None]:
    """The installed version of each top-level module's distribution (None if none)."""
    dists = _distributions()
    out: dict[str, str | None] = {}
    for mod in modules:
        names = sorted(dists.get(mod, []))
        try:
            out[mod] = ",".join(importlib.metadata.version(n) for n in names) or None
        except importlib.metadata.PackageNotFoundError:
            out[mod] = None
    return out


@lru_cache(maxsize=8)
def code_digest(root: Path = _ROOT) -> str:
    """SHA-256 of the code a camera's result depends on (see the module's docstring):
    the sources and data files of ``code_files()``, the versions of the distributions
    they import, Python's version and ``CACHE_FORMAT``."""
    files, others = code_files(TASK_MODULE, root)
    h = hashlib.sha256()
    head = {"format": CACHE_FORMAT, "python": sys.version, "imports": _versions(others)}
    h.update(json.dumps(head, sort_keys=True).encode())
    for path in files:
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _detector_digest(detector: str | None) -> str | None:
    """A detector file's digest, or for ``module:factory`` that module's source's."""
    if not detector:
        return None
    path = Path(detector)
    if ":" in detector and not path.exists() and not detector.lower().endswith(".onnx"):
        module = detector.partition(":")[0]
        try:
            spec = importlib.util.find_spec(module)
        except (ImportError, ValueError):
            spec = None
        origin = spec.origin if spec is not None else None
        return file_digest(Path(origin)) if origin else "missing"
    return file_digest(path)


def camera_key(
    site: Site, entry: CameraEntry, cfg: SyncConfig, detector: str | None, strict: bool
) -> str:
    """The cache key of one camera's result (hex SHA-256): its site-file entry, the
    site's own fields (name, root, every reference entry whole: its kind, ``sigma_m`` and
    ``bias_tau_s`` weigh in the fit) but not its other cameras and sensors, the contents
    of the files they name, the settings and the code."""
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
        "site": site.model_dump(mode="json", exclude={"cameras", "sensors"}),
        "camera": entry.model_dump(mode="json"),
        "inputs": inputs,
        "reference": refs,
        "config": dataclasses.asdict(cfg),
        "detector": (detector, _detector_digest(detector)),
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
