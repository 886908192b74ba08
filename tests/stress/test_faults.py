"""Faults of the reference cache (issue 8, "Faults"), end to end through `penumbra`.

A `penumbra reference` killed with SIGKILL while it renders, or while it writes the
entry, leaves no entry behind: the next call renders again and gets bit for bit what an
uninterrupted run gets; the killed process's locks do not block anyone (the kernel drops
an flock when its holder dies), and `penumbra cache info` counts only complete entries.
Two processes that need the same reference at once render it once and read the same
files.

The kills land where they are meant to by fault injection in the child process only: this
file is also a script (see `_inject` and the `__main__` block at the end) that patches one
function of harness.cache / harness.reference / harness.mitsuba_scene and then runs
`harness.cli.main`. Nothing in the package itself knows about it.
"""
from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
THIS = Path(__file__).resolve()

#: The reference every kill test interrupts (the command of the issue) and its settings
#: as harness.cli_common.ground_truth_settings makes them from these flags.
SCENE, SIZE, SPP, SEEDS = "box_on_plane", 48, 64, 2
REF_ARGS = ["reference", SCENE, "--width", str(SIZE), "--height", str(SIZE), "--spp", str(SPP),
            "--seeds", str(SEEDS), "--json"]
#: A scene with an environment map (written to root/work by harness.mitsuba_scene).
ENV_SCENE, ENV_SIZE, ENV_SPP = "env_checker", 32, 8
ENV_ARGS = ["reference", ENV_SCENE, "--width", str(ENV_SIZE), "--height", str(ENV_SIZE), "--spp", str(ENV_SPP),
            "--seeds", "2", "--json"]
#: A tiny suite for two concurrent `penumbra run`s: a hard-shadow and an environment-map
#: record (2 scenes → 2 reference and 2 oracle keys; env_mirrors also shares root/work).
TINY_SUITE = """\
[suite]
size = 32
spp = 4
seeds = 2
area_samples = 4

[[case]]
scenes = ["box_on_plane", "env_mirrors"]
techniques = ["shadow_map", "cubemap"]
"""
TIMEOUT = 300  # seconds for any child; a loaded 2-core box needs ~2–10 s per child

pytestmark = pytest.mark.mitsuba


# --- fault injection (runs in the child processes only) ----------------------------------


def _inject(faults: set[str], signals: Path, release: Path | None) -> None:
    """Patch the child before harness.cli.main runs. `signals`: a folder where the child
    touches marker files the test polls for; faults (comma-separated in $FAULTS):

    loop-render   when the reference is made, touch `rendering` and render again and
                  again (inside Mitsuba most of the time) until killed from outside;
    hold-render   when the reference is made, touch `rendering`, wait until `release`
                  exists, then render;
    mark-waiting  touch `waiting` just before taking a key lock (root/locks/*.lock);
    die-mid-exr   SIGKILL itself once the entry's variance.exr is half on disk (its
                  mean.exr is complete, its meta.json not yet written);
    die-before-rename  SIGKILL itself when the complete staging directory (EXRs and
                  meta.json) is about to be renamed into place;
    die-mid-envmap     SIGKILL itself once the scene's environment EXR is half on disk
                  (under the temporary name scenes.files.atomic_write renames from).
    """
    import harness.cache as cache
    import harness.mitsuba_scene as mitsuba_scene
    import harness.reference as reference

    def touch(name: str) -> None:
        (signals / name).touch()

    def die_half_written(path) -> None:
        os.truncate(path, os.stat(path).st_size // 2)
        os.kill(os.getpid(), signal.SIGKILL)

    render = reference._render_reference  # reference() looks the name up at call time
    if "loop-render" in faults:
        def looping(*args):
            touch("rendering")
            while True:
                render(*args)
        reference._render_reference = looping
    if "hold-render" in faults:
        def held(*args):
            touch("rendering")
            while not release.exists():
                time.sleep(0.01)
            return render(*args)
        reference._render_reference = held
    if "mark-waiting" in faults:
        hold = cache._hold
        def marked(path):
            if Path(path).parent.name == "locks":
                touch("waiting")
            return hold(path)
        cache._hold = marked
    if "die-mid-exr" in faults:
        write = cache.write_exr
        def dying(path, array):
            write(path, array)
            if Path(path).name == "variance.exr":
                die_half_written(path)
        cache.write_exr = dying
    if "die-before-rename" in faults:
        def publish(self, key, staging, final):
            os.kill(os.getpid(), signal.SIGKILL)
        cache.ReferenceCache._publish = publish
    if "die-mid-envmap" in faults:
        import scenes.files as files

        write_env = mitsuba_scene.write_exr
        def dying_env(path, image):
            def torn(tmp, final):  # the EXR is on disk under its temporary name: tear it, die
                die_half_written(tmp)
            files.os.replace = torn  # atomic_write's rename, in this doomed process only
            write_env(path, image)
        mitsuba_scene.write_exr = dying_env


# --- helpers -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())  # also sets DRJIT_LIBLLVM_PATH, which children inherit


@pytest.fixture(autouse=True)
def _variant(mi, monkeypatch):
    """In-process `penumbra` calls reuse the variant chosen once (no probe per call)."""
    monkeypatch.setenv("PENUMBRA_VARIANT", mi.variant())


def _child_env(mi, root: Path, **extra) -> dict:
    """The environment of a child `penumbra`: this cache root, the variant chosen once here
    (no probing per child), one numba thread (two children share two cores)."""
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PENUMBRA_CACHE": str(root), "PENUMBRA_VARIANT": mi.variant(),
           "NUMBA_NUM_THREADS": "1", "PYTHONPATH": path}
    env.update(extra)
    return env


def spawn(mi, root: Path, args, faults: str = "", signals: Path | None = None,
          release: Path | None = None) -> subprocess.Popen:
    """Start `penumbra ARGS` (this file as the script, so that `faults` can be injected)."""
    if signals is not None:
        signals.mkdir(parents=True, exist_ok=True)
    env = _child_env(mi, root, FAULTS=faults, FAULT_SIGNALS=str(signals or ""), FAULT_RELEASE=str(release or ""))
    return subprocess.Popen([sys.executable, str(THIS), *map(str, args)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"child timed out after {TIMEOUT} s: {err[-2000:]}")
    return proc.returncode, out, err


def wait_for(condition, proc: subprocess.Popen, what: str) -> None:
    """Poll `condition()` every 10 ms; fail if `proc` exits first or it takes too long."""
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"child exited ({proc.returncode}) before {what}: {err[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def is_locked(lock: Path) -> bool:
    """Whether another process holds `lock`'s flock (tried without blocking)."""
    fd = os.open(lock, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # also releases the lock if we got it


def penumbra(capsys, monkeypatch, root: Path, *args) -> tuple[int, dict]:
    """`penumbra ARGS --json` in this process on cache `root`: (exit code, parsed stdout)."""
    from harness import cli

    monkeypatch.setenv("PENUMBRA_CACHE", str(root))
    capsys.readouterr()
    rc = cli.main([str(a) for a in args])
    out = capsys.readouterr().out
    return rc, json.loads(out) if rc == 0 else {}


def arrays(entry_dir: Path) -> dict[str, np.ndarray]:
    """The float32 arrays of a cache entry, by name (mean, variance: (H, W, 3))."""
    from scenes.files import read_exr

    names = json.loads((entry_dir / "meta.json").read_text())["arrays"]
    return {name: read_exr(entry_dir / f"{name}.exr") for name in names}


def assert_bit_identical(got: dict, want: dict) -> None:
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name].dtype == want[name].dtype == np.float32 and got[name].shape == want[name].shape, name
        np.testing.assert_array_equal(got[name].view(np.uint32), want[name].view(np.uint32), err_msg=name)


def entry_dirs(root: Path) -> list[Path]:
    return sorted(p for p in root.glob("[0-9a-f][0-9a-f]/*") if p.is_dir())


def assert_only_complete_entries(capsys, monkeypatch, root: Path, expected: int) -> None:
    """`penumbra cache info` counts `expected` entries, and every entry directory on disk
    has its meta.json (no partial entry was published)."""
    rc, info = penumbra(capsys, monkeypatch, root, "cache", "info", "--json")
    assert rc == 0 and info["entries"] == expected, info
    dirs = entry_dirs(root)
    assert len(dirs) == expected and all((d / "meta.json").is_file() for d in dirs), dirs


def clean_reference(mi, root: Path, scene_name: str, size: int, spp: int):
    """The reference of an uninterrupted in-process run into a fresh cache; (key, arrays)."""
    import scenes
    from harness.cache import ReferenceCache
    from harness.reference import ReferenceSettings, reference

    settings = ReferenceSettings(spp=spp, seeds=2, area_samples=256)  # what the CLI flags give
    ref = reference(mi, scenes.load(scene_name, width=size, height=size), settings, ReferenceCache(root))
    assert not ref.cached
    return ref.path.name, arrays(ref.path)


@pytest.fixture(scope="module")
def baseline(mi, tmp_path_factory):
    """The uninterrupted reference of REF_ARGS: (key, arrays), from this process."""
    return clean_reference(mi, tmp_path_factory.mktemp("clean"), SCENE, SIZE, SPP)


# --- tests ---------------------------------------------------------------------------------


def test_reference_is_bit_identical_across_clean_runs(mi, baseline, tmp_path):
    """The assumption the kill tests rest on: with fixed seeds Mitsuba renders the same
    bits in a fresh `penumbra reference` process as in this one (same key, too: the CLI's
    settings are the ones `clean_reference` uses)."""
    key, want = baseline
    rc, out, err = finish(spawn(mi, tmp_path / "cache", REF_ARGS))
    assert rc == 0, err
    result = json.loads(out)
    assert result["cached"] is False
    assert Path(result["path"]).parent.name == key
    assert_bit_identical(arrays(Path(result["path"]).parent), want)


def test_kill_during_render_leaves_nothing_and_the_rerun_matches(mi, baseline, tmp_path, capsys, monkeypatch):
    """SIGKILL while the child is inside the reference render (holding the key lock): no
    entry, no staging directory, the lock is free; the rerun renders and equals the
    uninterrupted run."""
    key, want = baseline
    root, signals = tmp_path / "cache", tmp_path / "signals"
    lock = root / "locks" / f"{key}.lock"
    child = spawn(mi, root, REF_ARGS, "loop-render", signals)
    wait_for(lambda: (signals / "rendering").exists(), child, "the render")
    assert is_locked(lock)  # the child is inside get_or_create's critical section
    child.kill()
    assert finish(child)[0] == -signal.SIGKILL
    assert lock.exists() and not is_locked(lock)  # a stale lock file, but nobody holds it
    assert entry_dirs(root) == [] and list((root / "tmp").glob("*")) == []
    assert_only_complete_entries(capsys, monkeypatch, root, 0)

    rc, result = penumbra(capsys, monkeypatch, root, *REF_ARGS)
    assert rc == 0 and result["cached"] is False
    assert_bit_identical(arrays(Path(result["path"]).parent), want)
    assert_only_complete_entries(capsys, monkeypatch, root, 1)


@pytest.mark.parametrize("fault, left", [("die-mid-exr", ["mean.exr", "variance.exr"]),
                                         ("die-before-rename", ["mean.exr", "meta.json", "variance.exr"])],
                         ids=["mid-exr", "before-rename"])
def test_kill_during_write_leaves_no_entry_and_the_rerun_matches(mi, baseline, tmp_path, capsys, monkeypatch,
                                                                 fault, left):
    """SIGKILL in the middle of writing the entry (a half-written EXR) and with a complete
    staging directory about to be renamed: the staging leftovers are never taken for an
    entry, the killed writer's locks are free, the rerun renders and equals the
    uninterrupted run, and `cache clear` removes the leftovers."""
    key, want = baseline
    root = tmp_path / "cache"
    rc, _, err = finish(spawn(mi, root, REF_ARGS, fault, tmp_path / "signals"))
    assert rc == -signal.SIGKILL, err
    staging = [p for p in (root / "tmp").iterdir() if p.is_dir()]
    assert len(staging) == 1 and sorted(f.name for f in staging[0].iterdir()) == left
    staging_lock = staging[0].with_name(staging[0].name + ".lock")
    assert not is_locked(staging_lock) and not is_locked(root / "locks" / f"{key}.lock")
    assert_only_complete_entries(capsys, monkeypatch, root, 0)

    rc, result = penumbra(capsys, monkeypatch, root, *REF_ARGS)
    assert rc == 0 and result["cached"] is False
    assert_bit_identical(arrays(Path(result["path"]).parent), want)
    assert_only_complete_entries(capsys, monkeypatch, root, 1)
    rc, cleared = penumbra(capsys, monkeypatch, root, "cache", "clear", "--json")
    assert rc == 0 and cleared["removed"] == 1
    assert list((root / "tmp").iterdir()) == []  # the dead writer's staging dir and lock are gone


def test_kill_while_writing_the_environment_map_does_not_poison_the_cache(mi, tmp_path, capsys, monkeypatch):
    """SIGKILL with the scene's environment EXR half on disk (root/work, shared by every
    render of the scene): the next run must not load the torn file; it renders and equals
    an uninterrupted run. (Found by this test: envmap_file wrote in place and trusted any
    existing file, so one killed run broke every later reference of the scene.)"""
    root = tmp_path / "cache"
    rc, _, err = finish(spawn(mi, root, ENV_ARGS, "die-mid-envmap", tmp_path / "signals"))
    assert rc == -signal.SIGKILL, err
    assert list((root / "work").iterdir())  # the kill did land inside the write
    rc, result = penumbra(capsys, monkeypatch, root, *ENV_ARGS)
    assert rc == 0 and result["cached"] is False
    key, want = clean_reference(mi, tmp_path / "clean", ENV_SCENE, ENV_SIZE, ENV_SPP)
    assert Path(result["path"]).parent.name == key
    assert_bit_identical(arrays(Path(result["path"]).parent), want)


def test_two_processes_needing_one_reference_render_it_once(mi, baseline, tmp_path):
    """Two `penumbra reference` of one key started together: the one that gets the key
    lock (the winner) is held inside its render; the other waits on the lock, then finds
    the winner's entry and reports it cached without rendering; both name the same files,
    which equal the uninterrupted run."""
    key, want = baseline
    root, release = tmp_path / "cache", tmp_path / "release"
    signals = [tmp_path / "a", tmp_path / "b"]
    procs = [spawn(mi, root, REF_ARGS, "hold-render,mark-waiting", s, release) for s in signals]

    def rendering() -> list[int]:  # which children have entered the render
        return [i for i, s in enumerate(signals) if (s / "rendering").exists()]

    wait_for(rendering, procs[0], "a render")
    [winner] = rendering()
    loser = 1 - winner
    wait_for(lambda: (signals[loser] / "waiting").exists(), procs[loser], "the other's key lock")
    time.sleep(0.5)  # the other would be rendering (and touch `rendering`) by now if the lock let it in
    assert procs[loser].poll() is None and rendering() == [winner]
    release.touch()
    results = []
    for proc in procs:
        rc, out, err = finish(proc)
        assert rc == 0, err
        results.append(json.loads(out))
    assert results[winner]["cached"] is False and results[loser]["cached"] is True
    assert rendering() == [winner]
    assert results[0]["path"] == results[1]["path"] and Path(results[0]["path"]).parent.name == key
    assert_bit_identical(arrays(Path(results[0]["path"]).parent), want)


def _normalized(results: dict) -> list[dict]:
    """results.json's records without what may differ between two runs that share a
    cache: timings and which run rendered the ground truth (or the cached FLIP maps)."""
    records = []
    for record in results["records"]:
        r = {k: v for k, v in record.items() if k not in ("time_s", "passes", "reference")}
        r["reference"] = {k: v for k, v in record["reference"].items() if k not in ("cached", "oracles_cached")}
        r["passes"] = [p for p in record["passes"]
                       if p["name"] not in ("reference", "oracles", "metrics:flip", "metrics:env_flip")]
        records.append(r)
    return records


def test_two_concurrent_runs_on_one_cache_render_each_reference_once(mi, tmp_path, capsys, monkeypatch):
    """Two `penumbra run SUITE` at once on one cache: both exit 0; over both runs each
    reference and each oracle set was rendered by exactly one record (every other record
    says cached); the cache holds one complete entry per key and no leftovers; both
    results.json hold the same records."""
    root, suite = tmp_path / "cache", tmp_path / "tiny.toml"
    suite.write_text(TINY_SUITE)
    runs = [spawn(mi, root, ["run", suite, "--jobs", "1", "--out", tmp_path / name, "--json"]) for name in "ab"]
    for rc, _, err in map(finish, runs):
        assert rc == 0, err
    results = [json.loads((tmp_path / name / "results.json").read_text()) for name in "ab"]
    records = [r for res in results for r in res["records"]]
    assert len(records) == 4  # per run: box_on_plane · shadow_map, env_mirrors · cubemap
    references, oracles = {}, {}  # key → how many records rendered it
    for r in records:
        ref = r["reference"]
        ref_key = (r["scene"], ref["spp"], ref["seeds"], ref["integrator"]["max_depth"])
        references[ref_key] = references.get(ref_key, 0) + (not ref["cached"])
        oracles[r["scene"]] = oracles.get(r["scene"], 0) + (not ref["oracles_cached"])
    assert set(references.values()) == {1} and set(oracles.values()) == {1}, (references, oracles)
    assert_only_complete_entries(capsys, monkeypatch, root, len(references) + len(oracles))
    assert [p for p in (root / "tmp").iterdir()] == []
    assert _normalized(results[0]) == _normalized(results[1])


if __name__ == "__main__":  # a child process of the tests above: `penumbra ARGS` with faults
    _inject(set(filter(None, os.environ.get("FAULTS", "").split(","))), Path(os.environ.get("FAULT_SIGNALS") or "."),
            Path(os.environ["FAULT_RELEASE"]) if os.environ.get("FAULT_RELEASE") else None)
    from harness.cli import main

    sys.exit(main(sys.argv[1:]))
