"""`penumbra run --scheduler`: a suite on a Dask cluster (issue 9).

One 2-worker LocalCluster on loopback serves the module (spawned worker processes, one
thread each). Every cluster run gets a fresh reference cache, so the workers render the
ground truth themselves: equal metrics then mean the cluster reproduces the local run,
not that it read the local run's cache.
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from harness.cache import ReferenceCache
from harness.plan import plan
from harness.run import run
from harness.suite import Case, Suite

distributed = pytest.importorskip("distributed")

pytestmark = pytest.mark.mitsuba

# box_on_plane: three records of two units share one reference (path depth 2) and one
# oracle set. two_mirrors (a planar mirror): `forward` uses the default mirror recursion 1
# (path depth 1 + 2 = 3), like `mirror` at depth 1; `mirror` at depth 2 needs depth 4.
# So the suite needs 3 references and 2 oracle sets, 5 cache entries in all, from 4 units.
SUITE = Suite((Case("box_on_plane", "shadow_volume"),
               Case("box_on_plane", "shadow_map", {"slope_bias": 1.0, "bias": 0.0}),
               Case("box_on_plane", "shadow_map", {"slope_bias": 1.0, "bias": 0.003}),
               Case("two_mirrors", "forward"),
               Case("two_mirrors", "mirror", {"depth": 1}),
               Case("two_mirrors", "mirror", {"depth": 2})),
              size=32, spp=4, seeds=2, area_samples=4)
REFERENCES, ORACLES, UNITS = 2, 2, 4  # one reference per scene: mirror depths share theirs


@pytest.fixture(scope="module")
def cluster():
    from harness.distributed import local_cluster

    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("PENUMBRA_VARIANT", raising=False)
        with local_cluster(2) as c, distributed.Client(c.scheduler_address, set_as_default=False) as client:
            yield c, client


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The suite run locally (--jobs 1) with its own cache."""
    root = tmp_path_factory.mktemp("local")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENUMBRA_CACHE", str(root / "cache"))
        mp.delenv("PENUMBRA_VARIANT", raising=False)
        return run(SUITE, root / "out", jobs=1)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache for this test's cluster run (run() passes it to the tasks)."""
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("PENUMBRA_VARIANT", raising=False)
    return ReferenceCache(tmp_path / "cache")


def _entries(cache: ReferenceCache) -> list:
    """Every entry directory in the cache, each checked complete (meta.json readable and
    every array it lists present)."""
    dirs = sorted(p for p in cache.root.glob("[0-9a-f][0-9a-f]/*") if p.is_dir())
    for path in dirs:
        entry = cache.get(path.name)
        assert entry is not None, f"incomplete cache entry {path}"
        assert {f"{n}.exr" for n in entry.names} <= {f.name for f in path.iterdir()}
    return dirs


def _same_records(got: dict, want: dict) -> None:
    """Record for record: same cases in the same order, same metrics."""
    assert [(r["scene"], r["technique"], r["params"]) for r in got["records"]] == \
        [(r["scene"], r["technique"], r["params"]) for r in want["records"]]
    for g, w in zip(got["records"], want["records"]):
        assert g["metrics"] == w["metrics"], (g["technique"], g["params"])


def test_cluster_run_gives_the_local_runs_metrics(cluster, local, cache, tmp_path):
    c, _ = cluster
    seen = []
    got = run(SUITE, tmp_path / "out", scheduler=c.scheduler_address,
              progress=lambda done, total, case: seen.append((done, total)))
    _same_records(got, local)
    assert len(got["records"]) == len(SUITE.cases)
    n = len(SUITE.cases)
    assert seen == [(k, n) for k in range(1, n + 1)]  # one step per record, as the units finish
    assert got["environment"]["scheduler"] == c.scheduler_address
    assert (tmp_path / "out" / "results.json").exists()
    # the ground-truth tasks rendered everything before the units ran: no unit rendered
    assert all(r["reference"]["cached"] and r["reference"]["oracles_cached"] for r in got["records"])


def test_each_reference_is_rendered_once_across_the_cluster(cluster, cache, monkeypatch):
    from harness.distributed import execute_on_cluster
    from harness.variant import choose_variant

    c, client = cluster
    monkeypatch.setenv("PENUMBRA_VARIANT", choose_variant().variant)  # as run() does
    units, _ = plan(SUITE)
    assert len(units) == UNITS
    finished = []
    summary = execute_on_cluster(client, units, str(cache.root), lambda u, results: finished.append((u, results)))
    truths = summary["ground_truth"].values()
    rendered = [(t["part"], t["key"]) for t in truths if t["rendered"]]
    assert sorted(p for p, _ in rendered) == ["oracles"] * ORACLES + ["reference"] * REFERENCES
    assert len(set(rendered)) == len(rendered) == len(list(truths))  # one task per key, each rendered
    assert len(_entries(cache)) == REFERENCES + ORACLES  # and nothing else rendered anything
    records = [record for _, results in finished for _, record, _ in results]
    assert sorted(u.key for u, _ in finished) == sorted(u.key for u in units)
    assert all(r["reference"]["cached"] and r["reference"]["oracles_cached"] for r in records)


def _kill_a_busy_worker(client, timeout: float = 20.0) -> str:
    """SIGKILL the process of a worker that is running a task; returns its address. The
    worker with the most tasks assigned is chosen: one that has a single task may finish
    it between this look and the kill, and then nothing is taken back from it."""
    pids = client.run(os.getpid)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        processing = client.processing()
        busy = sorted((w for w, keys in processing.items() if keys and w in pids),
                      key=lambda w: -len(processing[w]))
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            return busy[0]
        time.sleep(0.05)
    raise AssertionError("no worker was running a task to kill")


def _rescheduled(client) -> int:
    """How many times the scheduler took a running task back from a worker that left
    (its transition log: (key, start, finish, recommendations, stimulus_id, time))."""
    def count(dask_scheduler):
        return sum(1 for t in dask_scheduler.transition_log
                   if t[1] == "processing" and t[2] == "released" and "worker" in str(t[4]))
    return client.run_on_scheduler(count)


def test_a_worker_killed_mid_run_still_gives_complete_equal_results(cluster, local, cache, tmp_path):
    c, client = cluster
    # A worker seen with a task may still finish it before the kill lands (then nothing
    # is taken back): each run kills once, up to three runs, until a task was rescheduled.
    for attempt in range(3):
        killed = []
        before = _rescheduled(client)

        def kill_once(done, total, case):
            if not killed:
                killed.append(_kill_a_busy_worker(client))

        got = run(SUITE, tmp_path / f"out{attempt}", scheduler=c.scheduler_address, progress=kill_once)
        assert killed
        _same_records(got, local)  # complete and equal, whether or not the kill hit a task
        client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker
        assert killed[0] not in client.nthreads()
        if _rescheduled(client) > before:
            break
    assert _rescheduled(client) > before  # the killed worker's task ran again elsewhere
    assert len(_entries(cache)) == REFERENCES + ORACLES  # whole entries, none twice (one dir per key)


def test_ctrl_c_cancels_the_runs_tasks_on_the_cluster(cluster, cache, tmp_path):
    c, client = cluster

    def interrupt(done, total, case):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(SUITE, tmp_path / "out", scheduler=c.scheduler_address, progress=interrupt)
    assert not (tmp_path / "out" / "results.json").exists()
    deadline = time.monotonic() + 30
    left = None
    while time.monotonic() < deadline:  # cancelled tasks leave the scheduler
        left = client.run_on_scheduler(lambda dask_scheduler: sorted(map(str, dask_scheduler.tasks)))
        if not left:
            break
        time.sleep(0.1)
    assert left == []


def test_unreachable_scheduler_is_one_line_exit_2_and_writes_nothing(penumbra, tmp_path):
    from clitools import assert_user_error

    out = tmp_path / "x"
    started = time.perf_counter()
    result = penumbra("run", "--quick", "--scheduler", "tcp://127.0.0.1:1", "--out", out)
    assert_user_error(result, "tcp://127.0.0.1:1", "unreachable")
    assert not out.exists()
    assert time.perf_counter() - started < 10  # refused at once, not after a retry loop


def test_a_scheduler_without_workers_or_with_threaded_workers_is_refused():
    from harness.distributed import QUIET_HTTP, ClusterError, connect

    quiet = dict(processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None,
                 scheduler_kwargs=QUIET_HTTP)
    with distributed.LocalCluster(n_workers=0, **quiet) as c:
        with pytest.raises(ClusterError, match="no worker joined within 1 s"):
            connect(c.scheduler_address, timeout=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, **quiet) as c:
        with pytest.raises(ClusterError, match="runs 2 threads.*--nthreads 1"):
            connect(c.scheduler_address, timeout=5)


def test_scene_hash_follows_the_content():
    import dataclasses

    from harness.ground_truth import scene_hash
    from scenes import load

    a, b = load("box_on_plane", width=32, height=32), load("box_on_plane", width=32, height=32)
    assert a is not b and scene_hash(a) == scene_hash(b)
    assert scene_hash(load("box_on_plane", width=48, height=48)) != scene_hash(a)
    moved = dataclasses.replace(a, camera=dataclasses.replace(a.camera, fov_y=a.camera.fov_y + 1))
    assert scene_hash(moved) != scene_hash(a)
    assert scene_hash(dataclasses.replace(a, name="renamed")) != scene_hash(a)  # names reach the renderers


def test_a_quick_run_on_the_cluster_equals_the_local_quick_run(cluster, tmp_path, monkeypatch, capsys):
    """`penumbra run SCENES --quick --scheduler …` against `--jobs 1`, record for record
    (two library scenes of the quick suite: one with hard lights, one with mirrors under an
    environment), each run on its own fresh cache."""
    import json

    from harness import cli

    c, _ = cluster
    monkeypatch.delenv("PENUMBRA_VARIANT", raising=False)
    results = {}
    for name, extra in (("local", ["--jobs", "1"]), ("cluster", ["--scheduler", c.scheduler_address])):
        monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / f"{name}-cache"))
        rc = cli.main(["run", "box_on_plane", "env_mirrors", "--quick", "--out", str(tmp_path / name), "--json",
                       *extra])
        assert rc == 0, capsys.readouterr().err
        results[name] = json.loads((tmp_path / name / "results.json").read_text())
    assert {r["scene"] for r in results["local"]["records"]} == {"box_on_plane", "env_mirrors"}
    _same_records(results["cluster"], results["local"])
    assert results["cluster"]["skipped"] == results["local"]["skipped"]
