"""`penumbra run --scheduler ADDRESS`: a suite's units as tasks on a Dask cluster (issue 9).

The task graph of one run (every key is a Dask key; see harness/plan.py for units):

    scene-<content hash>          one per distinct Scene: the loaded scene itself (camera,
                                  lights, materials, world-space meshes, environment pixels)
    reference-<cache key>         one per distinct path-traced reference: renders it into
                                  the reference cache, or finds it there
    oracles-<cache key>           one per distinct oracle set, likewise
    unit-<unit key>-<run token>   one per unit: `worker.execute` on a worker; depends on its
                                  scene and on every ground-truth task its cases read

Scenes travel as tasks whose argument is the Scene (pickled once into the graph, held by
the scheduler), not with `client.scatter`: scattered data lives only on the workers, so a
killed worker would lose it for good, while a task's result is recomputed. Workers fetch a
scene from each other by its key, so one copy crosses the network per worker, however
many units and ground-truth tasks use it; no path of the submitting machine is needed.

Ground-truth keys are the cache keys of harness.reference (`reference_key`,
`oracles_key`), computed without Mitsuba (harness.ground_truth) from the client's variant
choice and the installed Mitsuba version; a ground-truth task returns the key its worker
computed and a mismatch (a worker that renders with another variant or Mitsuba) is a
ClusterError. Submitting an existing key joins the task already there, so a reference
is rendered once cluster-wide however many records (or concurrent runs) need it; the
units then read it from the cache (their records say `cached: true`). The cache must therefore be
a path every worker sees (PENUMBRA_CACHE, or the run's cache_root); harness/cache.py
builds each entry in a staging directory, renames it into place and serialises writers
of one key with flock — on a shared POSIX file system (NFS v4 emulates flock with fcntl
locks) a worker killed mid-write leaves an unlocked staging directory and no entry.

Every task is submitted with retries=2; a killed worker's tasks are rescheduled by the
scheduler (up to `distributed.scheduler.allowed-failures` worker deaths per task).
"""
from __future__ import annotations

import dataclasses
import secrets
import socket
from urllib.parse import urlsplit

from .ground_truth import client_variant, ensure_ground_truth, ground_truth_needs, scene_hash

RETRIES = 2
GROUND_TRUTH_PRIORITY = 1_000_000  # before any unit: they wait on it anyway
#: The scheduler's HTTP routes on a free port: the default 8787 warns when taken.
QUIET_HTTP = {"dashboard_address": ":0"}


class ClusterError(ValueError):
    """The Dask cluster cannot run this suite (one line)."""


# --- connecting ------------------------------------------------------------------------


def _refused(address: str, timeout: float) -> str | None:
    """For a tcp:// (or scheme-less) address, a reason when nothing listens there, found
    with one plain socket connect; None otherwise (distributed itself would retry a
    refused connection until its timeout)."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme != "tcp":
        return None
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        return f"bad address: {exc}"
    if not host or port is None:
        return "bad address: expected tcp://HOST:PORT"
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return exc.strerror or type(exc).__name__


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def connect(address: str, timeout: float = 10):
    """A `distributed.Client` of the scheduler at `address` with at least one worker,
    every worker running one thread (numba's threads are a unit's parallelism, and two
    units in one process would share them). ClusterError (one line) otherwise."""
    why = _refused(address, timeout)
    if why:
        raise ClusterError(f"scheduler {address}: unreachable ({why})")
    try:
        client = _closing_client_class()(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"scheduler {address}: unreachable ({_one_line(exc)})") from None
    except Exception as exc:  # a bad address or TLS set-up, a peer that is no scheduler, …
        raise ClusterError(f"scheduler {address}: no Dask scheduler answered ({_one_line(exc)})") from None
    try:
        _check_workers(client, address, timeout)
    except BaseException:
        client.close()
        raise
    return client


def _closing_client_class():
    """distributed.Client, closed at once when it fails to connect: otherwise the half-made
    client's __del__ tries to close it at interpreter exit, waits 4 s and prints a
    traceback after the one error line."""
    from distributed import Client

    class ClosingClient(Client):
        def start(self, **kwargs):
            try:
                return super().start(**kwargs)
            except BaseException:
                try:
                    self.close(timeout=2)
                except Exception:  # noqa: BLE001 — the connection error is what matters
                    pass
                raise

    return ClosingClient


def _check_workers(client, address: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise ClusterError(f"scheduler {address}: no worker joined within {timeout:g} s "
                           f"(start one with: dask worker {address} --nthreads 1)") from None
    threads = client.nthreads()
    busy = sorted(w for w, n in threads.items() if n != 1)
    if busy:
        raise ClusterError(f"scheduler {address}: worker {busy[0]} runs {threads[busy[0]]} threads; "
                           "start workers with --nthreads 1 (numba's threads are the parallelism)")


def local_cluster(n_workers: int = 2, cache_root: str | None = None, **kwargs):
    """A LocalCluster for penumbra on this machine: spawned worker processes (Dr.Jit cannot
    be forked), one thread each, NUMBA_NUM_THREADS = OMP_NUM_THREADS (FLIP) = cores //
    workers, the variant chosen once here (no probe per worker), loopback only, no dashboard. kwargs go to
    LocalCluster."""
    from distributed import LocalCluster

    from .runtime import thread_environment, worker_threads
    from .variant import LLVM_ENV, OVERRIDE_ENV, choose_variant

    choice = choose_variant()
    env = {**thread_environment(worker_threads(n_workers)), OVERRIDE_ENV: choice.variant}
    if choice.llvm_path:
        env[LLVM_ENV] = choice.llvm_path
    if cache_root:
        env["PENUMBRA_CACHE"] = str(cache_root)
    options = dict(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address=None, env=env, scheduler_kwargs=QUIET_HTTP)
    options.update(kwargs)
    return LocalCluster(**options)


# --- the tasks (run on workers) --------------------------------------------------------


def _scene_content(scene):
    """The scene task: its argument is its result (held, and recomputable, by the
    cluster)."""
    return scene


def _unit_task(stub, scene, cache_root: str | None, *ground_truths):
    """Run one unit (worker.execute) with its scene put back; `ground_truths` are only
    dependencies (their entries are in the cache by now)."""
    from .runtime import keep_freed_memory
    from .worker import execute

    keep_freed_memory()  # as the local workers do (harness/worker.py worker_init)
    return execute(dataclasses.replace(stub, scene=scene), cache_root)


# --- planning the graph (on the client) ------------------------------------------------


def submit_all(client, units, cache_root: str | None, variant: str, version: str):
    """Submit the run's graph. Returns (unit futures {future: unit}, ground-truth futures
    {dask key: future}, scene futures)."""
    token = secrets.token_hex(4)
    scenes, truths, jobs = {}, {}, {}
    for unit in units:
        h = scene_hash(unit.scene)
        if h not in scenes:
            scenes[h] = client.submit(_scene_content, unit.scene, key=f"scene-{h}", retries=RETRIES,
                                      priority=GROUND_TRUTH_PRIORITY)
        deps = []
        for key, (part, settings) in ground_truth_needs(unit, variant, version).items():
            if key not in truths:
                truths[key] = client.submit(ensure_ground_truth, scenes[h], settings, cache_root, part, key=key,
                                            retries=RETRIES, priority=GROUND_TRUTH_PRIORITY)
            deps.append(truths[key])
        stub = dataclasses.replace(unit, scene=None)
        future = client.submit(_unit_task, stub, scenes[h], cache_root, *deps, key=f"unit-{unit.key}-{token}",
                               retries=RETRIES, priority=len(unit.cases))
        jobs[future] = unit
    return jobs, truths, list(scenes.values())


def _check_truth(key: str, result: dict) -> None:
    """The worker must have named the entry as the client did."""
    mine = key.split("-", 1)[1]
    if result["key"] != mine:
        raise ClusterError(f"worker {result['host']} (pid {result['pid']}) renders with {result['variant']} / "
                           f"Mitsuba {result['mitsuba']}, not this machine's choice: set PENUMBRA_VARIANT "
                           "and install the same Mitsuba on the client and the workers")


def execute_on_cluster(client, units, cache_root: str | None, on_done) -> dict:
    """Run every unit as a Dask task; on_done(unit, results) on the client as each
    finishes (results: worker.execute's [(case index, record, images)]). Ctrl-C or any
    error cancels the run's outstanding tasks on the cluster and re-raises. Returns
    {"ground_truth": {dask key: ensure_ground_truth's result}} (which worker rendered what)."""
    from distributed import as_completed

    if not units:
        return {"ground_truth": {}}
    variant, version = client_variant()
    jobs, truths, scenes = submit_all(client, units, cache_root, variant, version)
    names = {future: key for key, future in truths.items()}
    found = {}
    everything = [*jobs, *truths.values(), *scenes]
    try:
        for future in as_completed([*jobs, *truths.values()], loop=client.loop):
            result = _result(future)
            if future in names:
                _check_truth(names[future], result)
                found[names[future]] = result
            else:
                on_done(jobs[future], result)
    except BaseException:
        _cancel(client, everything)
        raise
    return {"ground_truth": found}


def _result(future):
    """The future's result; a task that kept killing workers is a ClusterError."""
    from distributed import KilledWorker

    try:
        return future.result()
    except KilledWorker as exc:
        raise ClusterError(f"task {future.key}: {_one_line(exc)} (out of memory?); the run is cancelled") from None


def _cancel(client, futures) -> None:
    """Cancel the run's tasks (best effort: the scheduler may already be gone)."""
    try:
        client.cancel(futures)
    except Exception:  # noqa: BLE001 — cancelling must not hide the original error
        pass
