"""Content-addressed cache of Mitsuba reference renders (docs/conventions.md, "The reference").

An entry is a directory ``root/<key[:2]>/<key>/`` holding one EXR file per array
(scenes.files: (H, W, 3) as channel RGB, (H, W) as Y, float32) and a ``meta.json``
sidecar. Writers build the entry in ``root/tmp/`` and ``os.rename`` the directory into
place, so an entry is either absent or complete; ``meta.json`` is written last, and a
directory without it is never returned. Each staging directory ``root/tmp/<name>/`` has a
sibling ``root/tmp/<name>.lock`` that its writer holds with ``flock`` until it is done, so
:meth:`ReferenceCache.clear` can tell a killed writer's leftovers from work in progress.
Concurrent runs that need the same reference serialise on ``root/locks/<key>.lock``
(:meth:`ReferenceCache.get_or_create`) and render it once.
"""
from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import shutil
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.files import read_exr, write_exr

META = "meta.json"
_KEY = re.compile(r"[0-9a-f]{64}")
_ARRAY_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def canonical(obj):
    """A JSON-able form of ``obj`` that depends only on its content: mappings (string keys)
    become dicts, lists and tuples lists, numpy scalars Python numbers, numpy arrays
    ``{"__ndarray__": {dtype, shape, sha256 of the bytes}}``, ±inf ``{"__float__": "inf"}``.
    NaN (also inside arrays) is a ValueError; other types are a TypeError."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.generic):
        return canonical(obj.item())
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return _canonical_float(obj)
    if isinstance(obj, Mapping):
        return _canonical_mapping(obj)
    if isinstance(obj, (list, tuple)):
        return [canonical(item) for item in obj]
    if isinstance(obj, np.ndarray):
        return _canonical_array(obj)
    raise TypeError(f"cannot make a cache key from {type(obj).__name__}: {obj!r:.80}")


def _canonical_float(value: float):
    """Finite floats stay floats (JSON writes them with repr); ±inf is tagged."""
    if math.isnan(value):
        raise ValueError("NaN in a cache key payload")
    return float(value) if math.isfinite(value) else {"__float__": repr(float(value))}


def _canonical_mapping(mapping: Mapping) -> dict:
    """Dict of canonical values; keys must be strings."""
    for key in mapping:
        if not isinstance(key, str):
            raise TypeError(f"cache key payload keys must be strings, got {key!r}")
    return {key: canonical(value) for key, value in mapping.items()}


def _canonical_array(array: np.ndarray) -> dict:
    """Dtype, shape and a digest of the bytes; object arrays and NaNs are refused."""
    if array.dtype.hasobject:
        raise TypeError("cannot make a cache key from an object array")
    if array.dtype.kind in "fc" and np.isnan(array).any():
        raise ValueError("NaN in an array of a cache key payload")
    digest = hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()
    return {"__ndarray__": {"dtype": array.dtype.str, "shape": list(array.shape),
                            "sha256": digest}}


def cache_key(payload: Mapping) -> str:
    """sha256 hex digest of the canonical JSON of ``payload`` (sorted keys, no spaces)."""
    text = json.dumps(canonical(payload), sort_keys=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def default_cache_root(environ: Mapping[str, str] = os.environ) -> Path:
    """``$PENUMBRA_CACHE``, else ``~/.cache/penumbra/references``."""
    root = environ.get("PENUMBRA_CACHE")
    return Path(root).expanduser() if root else Path.home() / ".cache/penumbra/references"


def _write_meta(directory: Path, names: list[str], key: str, meta: Mapping) -> dict:
    """Write the sidecar that marks an entry complete; returns it as read back."""
    text = json.dumps({"key": key, "arrays": names, "meta": dict(meta)}, indent=2,
                      sort_keys=True)
    (directory / META).write_text(text)
    return json.loads(text)


@dataclass(frozen=True)
class CacheEntry:
    """A complete cache entry; the arrays stay on disk until :meth:`arrays` reads them."""

    key: str
    path: Path
    meta: dict
    names: tuple[str, ...]

    def arrays(self, *names: str) -> dict[str, np.ndarray]:
        """The named arrays (all when none are named) as float32, read from the EXR files."""
        return {name: read_exr(self.path / f"{name}.exr") for name in names or self.names}


def _entry(key: str, path: Path, sidecar: dict) -> CacheEntry:
    """The entry a parsed ``meta.json`` describes."""
    return CacheEntry(key, path, sidecar["meta"], tuple(sidecar["arrays"]))


def _load_entry(key: str, path: Path) -> CacheEntry | None:
    """The entry in ``path``, or None when it has no readable ``meta.json``."""
    try:
        return _entry(key, path, json.loads((path / META).read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _check_key(key: str) -> str:
    """Keys are sha256 hex digests (they become file names)."""
    if not _KEY.fullmatch(key):
        raise ValueError(f"not a cache key (64 lower-case hex digits): {key!r}")
    return key


def _check_arrays(arrays: Mapping[str, np.ndarray]) -> None:
    """Array names become file names: letters, digits, '_', '.', '-'."""
    for name in arrays:
        if not _ARRAY_NAME.fullmatch(name):
            raise ValueError(f"bad cache array name {name!r}")


def _hold(path: Path) -> int:
    """Open (creating) ``path`` and take its exclusive flock; returns the descriptor. Retries
    when :meth:`ReferenceCache.clear` unlinked the file meanwhile, so that the lock held is
    always the one a newcomer would open."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


def _remove_if_unlocked(lock: Path, *victims: Path) -> bool:
    """Remove ``victims`` and ``lock`` unless another process holds ``lock``'s flock
    (a missing ``lock`` counts as free)."""
    try:
        fd = os.open(lock, os.O_RDWR)
    except FileNotFoundError:
        fd = None
    try:
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        for victim in victims:
            shutil.rmtree(victim, ignore_errors=True)
        lock.unlink(missing_ok=True)
        return True
    except BlockingIOError:
        return False
    finally:
        if fd is not None:
            os.close(fd)


@dataclass(frozen=True)
class ReferenceCache:
    """The reference cache under ``root`` (see the module docstring for the layout)."""

    root: Path = field(default_factory=default_cache_root)

    def __post_init__(self):
        object.__setattr__(self, "root", Path(self.root).expanduser())

    def entry_dir(self, key: str) -> Path:
        """Where the entry for ``key`` lives once complete."""
        return self.root / key[:2] / _check_key(key)

    def get(self, key: str) -> CacheEntry | None:
        """The complete entry for ``key``, or None."""
        return _load_entry(key, self.entry_dir(key))

    def put(self, key: str, arrays: Mapping[str, np.ndarray], meta: Mapping) -> CacheEntry:
        """Store ``arrays`` (as float32 EXR) and ``meta`` (JSON-able) under ``key``
        atomically. If another process completed the entry first, theirs is returned."""
        final = self.entry_dir(key)
        _check_arrays(arrays)
        with self._staging(key) as staging:
            for name, array in arrays.items():
                write_exr(staging / f"{name}.exr", array)
            sidecar = _write_meta(staging, list(arrays), key, meta)
            return self._publish(key, staging, final) or _entry(key, final, sidecar)

    def _publish(self, key: str, staging: Path, final: Path) -> CacheEntry | None:
        """Rename the staging directory to ``final``. Returns None when ours is now the
        entry, or the complete entry another process put there first."""
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(staging, final)
        except OSError as error:
            if error.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
            existing = self.get(key)
            if existing is not None:
                return existing
            shutil.rmtree(final)  # an incomplete directory (not made by put): replace it
            os.rename(staging, final)
        return None

    @contextmanager
    def _staging(self, key: str) -> Iterator[Path]:
        """A fresh directory in ``root/tmp`` whose sibling ``.lock`` is held while it is
        in use; removed afterwards unless it was renamed into place."""
        tmp = self.root / "tmp"
        tmp.mkdir(parents=True, exist_ok=True)
        staging = tmp / f"{key[:16]}.{os.getpid()}.{secrets.token_hex(6)}"
        lock = staging.with_name(staging.name + ".lock")
        fd = _hold(lock)
        try:
            staging.mkdir()
            yield staging
        finally:
            shutil.rmtree(staging, ignore_errors=True)
            lock.unlink(missing_ok=True)
            os.close(fd)

    @contextmanager
    def lock(self, key: str) -> Iterator[None]:
        """Hold an exclusive ``flock`` on ``root/locks/<key>.lock`` (blocks until free)."""
        locks = self.root / "locks"
        locks.mkdir(parents=True, exist_ok=True)
        fd = _hold(locks / f"{_check_key(key)}.lock")
        try:
            yield
        finally:
            os.close(fd)

    def get_or_create(self, key: str, make: Callable[[], tuple[Mapping[str, np.ndarray], Mapping]]
                      ) -> tuple[CacheEntry, bool]:
        """The entry for ``key``, calling ``make() -> (arrays, meta)`` to fill it when it is
        missing; processes sharing ``root`` call ``make`` once between them. Returns
        (entry, whether this call created it)."""
        entry = self.get(key)
        if entry is not None:
            return entry, False
        with self.lock(key):
            entry = self.get(key)
            if entry is not None:
                return entry, False
            arrays, meta = make()
            return self.put(key, arrays, meta), True

    def _entry_dirs(self) -> list[Path]:
        """Every ``root/xx/<key>`` directory, complete or not."""
        return [path for path in self.root.glob("[0-9a-f][0-9a-f]/*")
                if _KEY.fullmatch(path.name) and path.name[:2] == path.parent.name]

    def info(self) -> dict:
        """``{root, entries, bytes}``: complete entries and the bytes their files take."""
        entries = [path for path in self._entry_dirs() if _load_entry(path.name, path)]
        size = sum(f.stat().st_size for path in entries for f in path.iterdir() if f.is_file())
        return {"root": str(self.root), "entries": len(entries), "bytes": size}

    def clear(self) -> int:
        """Remove every entry (complete or not), the staging leftovers of killed writers
        and the key locks nobody holds; returns how many complete entries were removed.
        Live writers keep their staging directories; readers holding a CacheEntry may
        find its files gone."""
        removed = 0
        for path in self._entry_dirs():
            removed += _load_entry(path.name, path) is not None
            shutil.rmtree(path, ignore_errors=True)
        tmp = self.root / "tmp"
        for name in {path.name.removesuffix(".lock") for path in tmp.glob("*")}:
            _remove_if_unlocked(tmp / f"{name}.lock", tmp / name)
        for lock in (self.root / "locks").glob("*.lock"):
            _remove_if_unlocked(lock)
        return removed
