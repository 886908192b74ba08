"""Plots drawn in worker processes while the report writes its pictures.

A report's SVG plots need only records (plain dicts), and matplotlib spends a
plot's time in Python: with `jobs` > 1 they are drawn by `jobs` spawned processes
while the caller encodes the PNGs, and collected before the page is rendered. With
jobs = 1 each plot is drawn when it is submitted. Either way the SVG text is the same:
the plot functions are deterministic (svg.hashsalt, numpy's print options pinned).
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor


class Drawer:
    """submit(fn, *args, **kwargs) → Future of fn's result, drawn by min(jobs, CPUs)
    processes. fn and its arguments must
    pickle (module-level functions, plain data) when jobs > 1. Use as a context
    manager; leaving it waits for (or, on an error, cancels) what is still drawing."""

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, min(int(jobs), os.cpu_count() or 1))
        self._pool = None

    def submit(self, fn, *args, **kwargs) -> Future:
        if self.jobs == 1:
            future: Future = Future()
            try:
                future.set_result(fn(*args, **kwargs))
            except Exception as exc:  # raised again by result(), as a pool's future would
                future.set_exception(exc)
            return future
        if self._pool is None:
            # spawn: the caller may have loaded Dr.Jit/LLVM, which a fork cannot carry safely
            self._pool = ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"))
        return self._pool.submit(fn, *args, **kwargs)

    def __enter__(self) -> Drawer:
        return self

    def __exit__(self, exc_type, *_) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)
            self._pool = None

