"""Compile the rasterizer's numba kernels into their on-disk cache, in parallel
(`python -m harness.prebuild [--jobs N]`; scripts/setup.sh runs it).

numba compiles a `cache=True` kernel on its first call with a new set of argument types
and keeps the machine code beside its source (``__pycache__``); a later process loads it
in milliseconds. A fresh checkout has no such cache, so its first run or test session
spends minutes compiling, one kernel after another, in whichever process gets there
first. This compiles them up front, in `jobs` processes at once: every case of the quick
default suite is rendered at 16² (harness.worker's untimed warm-up render, which loads
every kernel the case's render needs), after the frame skeleton all of them share has
been compiled once, plus one tiny `bench raster` frame of each mode. Kernels that are
already cached only load, so a second prebuild costs seconds.

Nothing depends on it: a kernel it did not reach compiles on first use as before.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor


def _groups() -> list[list]:
    """The quick default suite's units (harness.plan) grouped by technique (a technique's
    own kernels then compile in one process), largest group first."""
    from .plan import plan
    from .run import default_suite

    units, _ = plan(default_suite(quick=True))
    by_technique: dict[str, list] = {}
    for unit in units:
        by_technique.setdefault(unit.technique, []).append(unit)
    return sorted(by_technique.values(), key=len, reverse=True)


def _warm(units) -> int:
    """Each case of `units` rendered once, small (harness.worker.warm_up's render, one
    case at a time); the number of cases."""
    import dataclasses

    from .worker import warm_up

    n = 0
    for unit in units:
        for case in unit.cases:
            warm_up(dataclasses.replace(unit, cases=(case,)))
            n += 1
    return n


def _bench_frames() -> int:
    """16² frames of each `bench raster` mode (its own shading path); 0 cases."""
    from .bench import bench_raster

    bench_raster(res=16, repeats=1, cases=("quad",))
    return 0


def prebuild(jobs: int) -> tuple[int, float]:
    """(suite cases rendered, wall seconds): the kernels compiled in `jobs` spawned
    processes."""
    import dataclasses

    from .runtime import worker_threads
    from .worker import worker_init

    start = time.perf_counter()
    groups = _groups()
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(jobs, mp_context=context, initializer=worker_init,
                             initargs=(worker_threads(jobs),)) as pool:
        # The skeleton every render shares (camera pass, interpolation, shading, assembly)
        # first, in one process: two processes would compile the same kernels at once.
        first = groups[0][0]
        pool.submit(_warm, [dataclasses.replace(first, cases=first.cases[:1])]).result()
        futures = [pool.submit(_bench_frames)] + [pool.submit(_warm, g) for g in groups]
        n = sum(f.result() for f in futures)
    return n, time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.prebuild", description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="processes (default: the cores)")
    args = parser.parse_args(argv)
    jobs = max(1, args.jobs)
    n, wall = prebuild(jobs)
    print(f"prebuild: the numba kernels of {n} suite cases and bench raster compiled or loaded in {wall:.1f} s "
          f"({jobs} process{'es' if jobs > 1 else ''})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
