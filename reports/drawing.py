"""Plots drawn in worker processes and pictures written on threads, while the report
goes on with its next scene.

A report's SVG plots need only records (plain dicts), and matplotlib spends a
plot's time in Python: with `jobs` > 1 they are drawn by `jobs` spawned processes
while the caller encodes the PNGs, and collected before the page is rendered. A
picture is numpy work on one image and a PNG encoding, both of which release the GIL
(numpy's loops over arrays, Pillow's zlib encoder): with `jobs` > 1 they run on `jobs`
threads of the report's process. With jobs = 1 each plot and picture is made when it
is submitted. Either way the SVG text and the PNG files are the same: the plot
functions are deterministic (svg.hashsalt, numpy's print options pinned) and each
picture is its own file.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor


def _done(fn, args, kwargs) -> Future:
    """A Future already holding fn(*args, **kwargs) (or the exception it raised, raised
    again by result(), as a pool's future would)."""
    future: Future = Future()
    try:
        future.set_result(fn(*args, **kwargs))
    except Exception as exc:
        future.set_exception(exc)
    return future


class Drawer:
    """submit(fn, *args, **kwargs) → Future of fn's result, drawn by min(jobs, CPUs)
    processes; picture(fn, *args, **kwargs) → Future of fn's result, made by as many
    threads. submit's fn and its arguments must pickle (module-level functions, plain
    data) when jobs > 1. Use as a context manager; leaving it waits for (or, on an
    error, cancels) what is still drawing."""

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, min(int(jobs), os.cpu_count() or 1))
        self._pool = None
        self._threads = None

    def submit(self, fn, *args, **kwargs) -> Future:
        if self.jobs == 1:
            return _done(fn, args, kwargs)
        if self._pool is None:
            # spawn: the caller may have loaded Dr.Jit/LLVM, which a fork cannot carry safely
            self._pool = ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"))
        return self._pool.submit(fn, *args, **kwargs)

    def picture(self, fn, *args, **kwargs) -> Future:
        if self.jobs == 1:
            return _done(fn, args, kwargs)
        if self._threads is None:
            self._threads = ThreadPoolExecutor(self.jobs, thread_name_prefix="picture")
        return self._threads.submit(fn, *args, **kwargs)

    def __enter__(self) -> Drawer:
        return self

    def __exit__(self, exc_type, *_) -> None:
        for pool in (self._threads, self._pool):
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=exc_type is not None)
        self._pool = self._threads = None

