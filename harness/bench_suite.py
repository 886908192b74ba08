"""`penumbra bench suite`: whole `penumbra run`s of the default suite, as a user runs it.

Three runs in a fresh cache, each a `penumbra run --jobs N` subprocess:

- **cold**: an empty cache — references, oracles and FLIP maps all made;
- **cold, FLIP cached**: the same, with only the FLIP maps left in the cache (they are
  cached by image content, and the renders are deterministic): cold − this run is the
  wall time FLIP costs a cold run;
- **warm**: everything cached, the technique frames and metrics still made.

Each process's peak resident memory (Linux VmHWM) is sampled every 50 ms for the run's
process and its descendants (the workers, the report's drawing processes), grouped by
role.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The issue's whole-run targets: wall seconds, peak MB per process, FLIP's share of a cold run.
TARGETS = {"cold_s": 60.0, "warm_s": 8.0, "peak_mb": 600.0, "flip_share": 0.25}

_POLL_S = 0.05


def _children() -> dict[int, list[int]]:
    """ppid → [pid] of every process (from /proc; {} where there is none)."""
    out: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])  # the field after the state
        out.setdefault(ppid, []).append(int(entry.name))
    return out


def _tree(root: int) -> list[int]:
    kids, todo, found = _children(), [root], []
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo += kids.get(pid, [])
    return found


def _role(pid: int, root: int) -> str:
    if pid == root:
        return "main"
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "other"
    if "resource_tracker" in cmd:
        return "resource tracker"
    return "worker" if "spawn_main" in cmd or "forkserver" in cmd else "other"


def _peak_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def timed_run(out: Path, cache: Path, jobs: int, targets=()) -> dict:
    """One `penumbra run [targets]` subprocess (no targets: the default suite): {wall_s,
    peaks_mb: {role: MB}, processes: {role: count}, flip_maps: {ran, reused}}. Raises
    RuntimeError when the run fails."""
    cmd = [sys.executable, "-m", "harness", "run", *targets, "--out", str(out), "--jobs", str(jobs), "--json"]
    env = {**os.environ, "PENUMBRA_CACHE": str(cache)}
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peaks: dict[int, tuple[str, float]] = {}
    while proc.poll() is None:
        for pid in _tree(proc.pid):
            mb = _peak_mb(pid)
            if mb is not None:
                role = peaks[pid][0] if pid in peaks else _role(pid, proc.pid)
                peaks[pid] = (role, max(mb, peaks.get(pid, ("", 0.0))[1]))
        time.sleep(_POLL_S)
    wall = time.perf_counter() - start
    stdout, stderr = proc.communicate()
    if proc.returncode not in (0, 1):  # 1: a threshold failed, the run itself completed
        raise RuntimeError(f"penumbra run exited {proc.returncode}: {stderr.strip()[-500:]}")
    by_role: dict[str, float] = {}
    counts: dict[str, int] = {}
    for role, mb in peaks.values():
        by_role[role] = max(by_role.get(role, 0.0), mb)
        counts[role] = counts.get(role, 0) + 1
    return {"wall_s": wall, "peaks_mb": by_role, "processes": counts, "flip_maps": _flip_passes(out)}


def _flip_passes(out: Path) -> dict:
    """How many FLIP maps the run evaluated and how many it read from the cache."""
    found = {"ran": 0, "reused": 0}
    try:
        records = json.loads((out / "results.json").read_text())["records"]
    except (OSError, ValueError, KeyError):
        return found
    for r in records:
        for p in r.get("passes", []):
            if p.get("name") in ("metrics:flip", "metrics:env_flip") and p.get("status") in found:
                found[p["status"]] += 1
    return found


def _keep_only_flip_maps(cache: Path) -> None:
    """Empty the cache but for its FLIP maps (ROOT/metrics: compare.metric_cache)."""
    for entry in cache.iterdir():
        if entry.name != "metrics":
            shutil.rmtree(entry) if entry.is_dir() else entry.unlink()


def bench_suite(jobs: int = 2, repeats: int = 1, progress=None, targets=()) -> dict:
    """`repeats` rounds of (cold, cold with the FLIP maps cached, warm) in fresh caches
    (targets: `penumbra run`'s; none, the default suite):
    {"rounds": [{cold, cold_flip_cached, warm}], "cold_s", "cold_flip_cached_s", "warm_s"
    (medians), "flip_share" (1 − median no-FLIP / median cold), "peaks_mb" (role → the
    largest over every run)}."""
    rounds = []
    with tempfile.TemporaryDirectory(prefix="penumbra-bench-suite-") as tmp:
        for k in range(repeats):
            cache = Path(tmp) / f"cache{k}"
            cache.mkdir()
            row = {}
            for name in ("cold", "cold_flip_cached", "warm"):
                if name == "cold_flip_cached":
                    _keep_only_flip_maps(cache)
                out = Path(tmp) / f"out{k}-{name}"
                row[name] = timed_run(out, cache, jobs, targets)
                shutil.rmtree(out, ignore_errors=True)
                if progress:
                    progress(k, name, row[name])
            rounds.append(row)
            shutil.rmtree(cache, ignore_errors=True)

    def median(name):
        values = sorted(r[name]["wall_s"] for r in rounds)
        return values[len(values) // 2]

    peaks: dict[str, float] = {}
    for r in rounds:
        for run in r.values():
            for role, mb in run["peaks_mb"].items():
                peaks[role] = max(peaks.get(role, 0.0), mb)
    cold, no_flip = median("cold"), median("cold_flip_cached")
    return {"jobs": jobs, "repeats": repeats, "rounds": rounds, "cold_s": cold, "cold_flip_cached_s": no_flip,
            "warm_s": median("warm"), "flip_share": max(0.0, 1.0 - no_flip / cold), "peaks_mb": peaks,
            "targets": TARGETS}
