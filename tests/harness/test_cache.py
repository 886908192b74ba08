"""The content-addressed reference cache: keys, EXR round trips, locking, crash safety."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness.cache import CacheEntry, ReferenceCache, cache_key, canonical, default_cache_root

REPO = Path(__file__).resolve().parents[2]
KEY = cache_key({"scene": "test"})


@pytest.fixture
def cache(tmp_path) -> ReferenceCache:
    return ReferenceCache(tmp_path / "cache")


def rgb(seed: int = 0, shape=(6, 7, 3)) -> np.ndarray:
    return np.random.default_rng(seed).random(shape, dtype=np.float32)


def spawn(code: str, *args: str) -> subprocess.Popen:
    """Start ``code`` with ``args`` in a fresh interpreter that can import the repository."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(path: Path, process: subprocess.Popen, timeout: float = 30) -> None:
    """Wait until ``process`` creates ``path``; fail early if it exits instead."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert process.poll() is None, process.communicate()[1][-2000:]
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)


# --- keys -----------------------------------------------------------------------------

def test_key_ignores_dict_order():
    a = {"camera": {"fov": 45.0, "size": [64, 64]}, "spp": 16, "variant": "llvm_ad_rgb"}
    b = {"variant": "llvm_ad_rgb", "spp": 16, "camera": {"size": [64, 64], "fov": 45.0}}
    assert cache_key(a) == cache_key(b)
    assert len(cache_key(a)) == 64


def test_key_changes_with_any_float_bit():
    base = {"light": [0.1, 0.2, 0.3]}
    assert cache_key(base) != cache_key({"light": [0.1, 0.2, np.nextafter(0.3, 1.0)]})
    assert cache_key({"x": 1}) != cache_key({"x": 1.0})
    assert cache_key({"x": float("inf")}) != cache_key({"x": "inf"})


def test_key_hashes_arrays_by_content():
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    strided = np.zeros((3, 8), dtype=np.float32)[:, ::2]
    strided[...] = values
    assert cache_key({"v": values}) == cache_key({"v": values.copy()})
    assert cache_key({"v": values}) == cache_key({"v": strided})
    assert cache_key({"v": values}) != cache_key({"v": values.reshape(4, 3)})
    assert cache_key({"v": values}) != cache_key({"v": values.astype(np.float64)})
    changed = values.copy()
    changed[2, 3] += 1
    assert cache_key({"v": values}) != cache_key({"v": changed})


def test_canonical_forms():
    assert canonical({"b": (1, np.float32(0.5)), "a": [np.int64(3), True, None]}) == {
        "a": [3, True, None], "b": [1, 0.5]}
    assert canonical(float("-inf")) == {"__float__": "-inf"}


@pytest.mark.parametrize("payload", [{"x": float("nan")}, {"x": np.array([1.0, np.nan])}])
def test_nan_is_refused(payload):
    with pytest.raises(ValueError, match="NaN"):
        cache_key(payload)


@pytest.mark.parametrize("payload", [{1: "a"}, {"x": object()}, {"x": {1, 2}}])
def test_unhashable_payloads_are_refused(payload):
    with pytest.raises(TypeError):
        cache_key(payload)


# --- put / get ------------------------------------------------------------------------

def test_round_trip_is_exact_including_strided_views(cache):
    color = rgb()
    depth = np.random.default_rng(1).random((6, 7), dtype=np.float32)
    wide = rgb(2, (12, 21, 3))
    view = wide[::2, ::3]
    transposed = rgb(3, (7, 6, 3)).transpose(1, 0, 2)
    meta = {"spp": 64, "noise": [0.01, 0.02], "variant": "llvm_ad_rgb"}
    put = cache.put(KEY, {"RGB": color, "depth": depth, "view": view, "t": transposed}, meta)
    entry = cache.get(KEY)
    assert entry == put and entry.meta == meta
    arrays = entry.arrays()
    assert list(arrays) == ["RGB", "depth", "view", "t"]
    for name, original in [("RGB", color), ("depth", depth), ("view", view), ("t", transposed)]:
        assert arrays[name].dtype == np.float32 and np.array_equal(arrays[name], original)
    assert list(entry.arrays("depth")) == ["depth"]


def test_get_of_a_missing_key_is_none(cache):
    assert cache.get(KEY) is None


def test_bad_keys_and_shapes_are_refused(cache):
    with pytest.raises(ValueError, match="cache key"):
        cache.get("../../etc")
    with pytest.raises(ValueError, match="shape"):
        cache.put(KEY, {"RGB": np.zeros((4, 4, 4), np.float32)}, {})
    with pytest.raises(ValueError, match="name"):
        cache.put(KEY, {"../x": np.zeros((4, 4), np.float32)}, {})
    assert cache.get(KEY) is None and not any((cache.root / "tmp").iterdir())


def test_second_put_keeps_the_first_entry(cache):
    cache.put(KEY, {"RGB": rgb(0)}, {"run": 1})
    again = cache.put(KEY, {"RGB": rgb(1)}, {"run": 2})
    assert again.meta == {"run": 1}
    assert np.array_equal(again.arrays()["RGB"], rgb(0))
    assert not any((cache.root / "tmp").iterdir())


def test_get_or_create_makes_once(cache):
    calls = []

    def make():
        calls.append(1)
        return {"RGB": rgb()}, {"spp": 4}

    first, created = cache.get_or_create(KEY, make)
    second, created_again = cache.get_or_create(KEY, make)
    assert (created, created_again) == (True, False)
    assert calls == [1] and first == second


RACER = """
import sys, time
from pathlib import Path
import numpy as np
from harness.cache import ReferenceCache
root, key, me = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
(root / f"ready-{me}").touch()
while not all((root / f"ready-{n}").exists() for n in "ab"):
    time.sleep(0.01)

def make():
    with open(root / "made.txt", "a") as f:
        f.write(me + "\\n")
    time.sleep(0.5)
    return {"RGB": np.full((4, 4, 3), 0.25, np.float32)}, {"by": me}

entry, created = ReferenceCache(root / "cache").get_or_create(key, make)
print(created, entry.meta["by"])
"""


def test_two_processes_racing_make_it_once(tmp_path):
    racers = [spawn(RACER, str(tmp_path), KEY, me) for me in "ab"]
    outputs = [racer.communicate(timeout=60) for racer in racers]
    assert [racer.returncode for racer in racers] == [0, 0], outputs
    made = (tmp_path / "made.txt").read_text().split()
    assert len(made) == 1
    results = sorted(out.split()[0] for out, _ in outputs)
    assert results == ["False", "True"]
    assert {out.split()[1] for out, _ in outputs} == set(made)


KILLED_WRITER = """
import sys, time
from pathlib import Path
import numpy as np
import harness.cache as cache_module
root, key = Path(sys.argv[1]), sys.argv[2]

def stall(*args):
    (root / "inside").touch()
    time.sleep(120)

cache_module._write_meta = stall
cache_module.ReferenceCache(root / "cache").get_or_create(
    key, lambda: ({"RGB": np.ones((4, 4, 3), np.float32)}, {}))
"""


def test_a_killed_writer_leaves_nothing_that_get_returns(tmp_path):
    cache = ReferenceCache(tmp_path / "cache")
    writer = spawn(KILLED_WRITER, str(tmp_path), KEY)
    try:
        wait_for(tmp_path / "inside", writer)
        staging = [p for p in (cache.root / "tmp").iterdir() if p.is_dir()]
        assert [p.name for p in staging[0].iterdir()] == ["RGB.exr"]
        assert cache.clear() == 0 and staging[0].exists()  # a live writer keeps its work
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait(timeout=30)
    assert cache.get(KEY) is None and cache.info()["entries"] == 0
    assert cache.clear() == 0
    assert list((cache.root / "tmp").iterdir()) == []
    entry, created = cache.get_or_create(KEY, lambda: ({"RGB": rgb()}, {}))  # lock was freed
    assert created and np.array_equal(entry.arrays()["RGB"], rgb())


def test_an_incomplete_entry_is_ignored_cleared_and_replaced(cache):
    broken = cache.root / KEY[:2] / KEY
    broken.mkdir(parents=True)
    (broken / "RGB.exr").write_bytes(b"partial")
    assert cache.get(KEY) is None and cache.info()["entries"] == 0
    entry = cache.put(KEY, {"RGB": rgb()}, {"ok": True})
    assert entry.meta == {"ok": True} and cache.get(KEY) == entry
    (broken / "meta.json").unlink()
    assert cache.get(KEY) is None
    assert cache.clear() == 0 and not broken.exists()


def test_info_and_clear_count_entries(cache):
    assert cache.info() == {"root": str(cache.root), "entries": 0, "bytes": 0}
    for n in range(2):
        cache.put(cache_key({"n": n}), {"RGB": rgb(n)}, {"n": n})
    info = cache.info()
    files = [f for f in cache.root.rglob("*") if f.is_file() and f.suffix in (".exr", ".json")]
    assert info["entries"] == 2 and info["bytes"] == sum(f.stat().st_size for f in files)
    cache.get_or_create(KEY, lambda: ({"RGB": rgb()}, {}))
    assert cache.clear() == 3
    assert cache.info()["entries"] == 0 and list((cache.root / "locks").iterdir()) == []


def test_meta_json_is_the_sidecar(cache):
    entry = cache.put(KEY, {"RGB": rgb()}, {"spp": 8})
    sidecar = json.loads((entry.path / "meta.json").read_text())
    assert sidecar == {"key": KEY, "arrays": ["RGB"], "meta": {"spp": 8}}
    assert isinstance(entry, CacheEntry) and entry.path == cache.root / KEY[:2] / KEY


def test_default_root(monkeypatch, tmp_path):
    assert default_cache_root({"PENUMBRA_CACHE": str(tmp_path)}) == tmp_path
    assert default_cache_root({}) == Path.home() / ".cache/penumbra/references"
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "c"))
    assert ReferenceCache().root == tmp_path / "c"
