#!/usr/bin/env python3
"""Mutation smoke check: do the tests notice plausible one-line bugs? (a developer tool,
not part of `make test`)

    make mutants                                   # every mutant, one after the other
    make mutants MUTANTS_FLAGS="--only pcf_off_centre,band_default --jobs 2"
    .venv/bin/python scripts/mutants.py --list     # the mutants, their files and tests
    .venv/bin/python scripts/mutants.py --only brdf_pi --timeout 300

Each mutant in MUTANTS is one plausible bug: an id, a one-line description, a file, the
exact source text to replace (with enough context to occur exactly once: if it is not
found exactly once the script stops with an error, so a refactor that moves the code is
noticed instead of silently checking nothing) and its replacement, and the tests that
should catch it (pytest node ids or files, optionally narrowed with -k / -m).

For each mutant, the working tree as it is now (tracked files and untracked files git
does not ignore, uncommitted edits included: `git ls-files --cached --others
--exclude-standard`) is copied into a temporary directory, the mutation is applied there
and its tests run there with the repository's .venv python:
    python -m pytest -x -q -p no:cacheprovider -rfE TESTS [-k K] [-m M]
with PENUMBRA_CACHE the usual reference cache ($PENUMBRA_CACHE, else
~/.cache/penumbra/references; --cache to choose another: references are keyed by scene
content, not code, so a mutant of the ground-truth code must name tests that render into
their own tmp cache) and NUMBA_CACHE_DIR one per job slot (kernels compile once per slot,
then only the mutated file recompiles). First a baseline: the union of every selected
mutant's test paths on the unmutated copy, which must pass, else the script stops.

A mutant is caught when its tests fail (or time out: "timeout"), and survives when they
pass. Prints a table (id, result, the first failing test, seconds, description).
Exit 0 when every mutant is caught, 1 when any survives (or its tests select nothing),
2 for bad usage, a mutant whose text is not found exactly once, or a failing baseline.
"""
from __future__ import annotations

import argparse
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rasterizer", "harness", "scenes", "reports")


@dataclass(frozen=True)
class Mutant:
    """One plausible bug: `find` (exactly once in `path`) becomes `replace`; `tests` (node
    ids or files) should then fail; `k` / `marker`: optional -k / -m selection."""

    id: str
    description: str
    path: str
    find: str
    replace: str
    tests: tuple[str, ...]
    k: str = ""
    marker: str = ""


@dataclass(frozen=True)
class Outcome:
    """A pytest run: result is caught, timeout, survived, no tests or error."""

    mutant: Mutant | None
    result: str
    by: str
    seconds: float
    output: str = ""


SM = "rasterizer/shadowlookup.py"
CUBE = "rasterizer/cubefaces.py"
SV = "rasterizer/techniques/shadow_volume.py"
METRICS = "harness/metrics.py"

MUTANTS = (
    Mutant("sm_bias_sign", "shadow map: the constant depth bias added to the receiver's depth instead of subtracted",
           SM, "zs = np.float64(depth[0, np.uint64(row), np.uint64(col)])\n"
               "                for b in range(n_b):\n"
               "                    if zr - biases[b] <= zs:",
           "zs = np.float64(depth[0, np.uint64(row), np.uint64(col)])\n"
           "                for b in range(n_b):\n"
           "                    if zr + biases[b] <= zs:",
           ("tests/rasterizer/test_shadow_map.py",)),
    Mutant("sm_cube_face", "cube faces: the +Y face's tc axis flipped in the GL table (the face is mirrored)",
           CUBE, "FACE_TC = _table([[0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],",
           "FACE_TC = _table([[0, -1, 0], [0, -1, 0], [0, 0, -1], [0, 0, -1],",
           ("tests/rasterizer/test_shadow_map.py", "tests/rasterizer/test_cubemap.py")),
    Mutant("env_cube_face", "cube faces: a texel's direction with t running the wrong way (the inverse of the lookup)",
           CUBE, "return face_point(face, 1.0, 2.0 * s - 1.0, 2.0 * t - 1.0)",
           "return face_point(face, 1.0, 2.0 * s - 1.0, 1.0 - 2.0 * t)",
           ("tests/rasterizer/test_cubemap.py",)),
    Mutant("brdf_pi", "diffuse BRDF: albedo instead of albedo/π",
           "rasterizer/shading.py", "f = albedo[m, c] * inv_pi + spec[m, c] * lobe",
           "f = albedo[m, c] + spec[m, c] * lobe",
           ("tests/rasterizer/test_shading.py",)),
    Mutant("acne_leak_swap", "metrics: the lit and shadowed outside-band pixel sets exchanged (acne ↔ leak)",
           METRICS, "lit_out, dark_out = ok & ~band & lit, ok & ~band & ~lit",
           "dark_out, lit_out = ok & ~band & lit, ok & ~band & ~lit",
           ("tests/harness/test_metrics.py",)),
    Mutant("sv_no_far_cap", "shadow volume: z-fail's far cap (back faces at infinity) not drawn",
           SV, "            parts.append(c.rep[~lit] + n)  # far cap: back-facing triangles at infinity\n",
           "            pass  # far cap: back-facing triangles at infinity\n",
           ("tests/rasterizer/test_shadow_volume.py",)),
    Mutant("sv_zpass_back_incr", "shadow volume: z-pass back faces increment instead of decrement the stencil",
           SV, "StencilState(True, StencilFace(dppass=StencilOp.INCR_WRAP), StencilFace(dppass=StencilOp.DECR_WRAP))",
           "StencilState(True, StencilFace(dppass=StencilOp.INCR_WRAP), StencilFace(dppass=StencilOp.INCR_WRAP))",
           ("tests/rasterizer/test_shadow_volume.py",)),
    Mutant("raster_half_pixel", "rasterizer: pixel centres at integer coordinates (no +½ pixel)",
           "rasterizer/raster.py", "HALF = 128.0  # pixel centre offset", "HALF = 0.0  # pixel centre offset",
           ("tests/rasterizer/test_pipeline.py", "tests/rasterizer/test_shading.py")),
    Mutant("rays_half_pixel", "camera rays (the oracles' and the reference's): no +½ pixel in x",
           "rasterizer/geometry.py", "xs = ((np.arange(w) + 0.5) / w * 2 - 1) * t * w / h",
           "xs = (np.arange(w) / w * 2 - 1) * t * w / h",
           ("tests/rasterizer/test_shading.py", "tests/harness/test_ground_truth.py")),
    Mutant("perspective_interp", "rasterizer: barycentrics interpolated linearly in screen space (no 1/w)",
           "rasterizer/raster.py", "q0, q1, q2 = q0 * inv_sum, q1 * inv_sum, q2 * inv_sum",
           "q0, q1, q2 = 1.0 - s1 - s2, s1, s2",
           ("tests/rasterizer/test_pipeline.py",)),
    Mutant("pcf_off_centre", "shadow map: the PCF grid runs 0..pcf−1 texels instead of −pcf/2..pcf/2",
           SM, "g = np.arange(-h, h + 1, dtype=np.float64)", "g = np.arange(pcf, dtype=np.float64)",
           ("tests/rasterizer/test_shadow_map.py",)),
    Mutant("band_default", "compare: the default boundary band 0 px instead of 2",
           "harness/compare.py", "band_px: float = 2.0, memo=None,", "band_px: float = 0.0, memo=None,",
           ("tests/harness/test_compare.py", "tests/harness/test_metrics.py")),
    Mutant("planar_matrix_sign", "planar shadow: Blinn's matrix (π·l) I + l πᵀ instead of − l πᵀ",
           "rasterizer/transforms.py", "return float(pi @ lt) * np.eye(4) - np.outer(lt, pi)",
           "return float(pi @ lt) * np.eye(4) + np.outer(lt, pi)",
           ("tests/rasterizer/test_transforms.py", "tests/rasterizer/test_planar.py")),
    Mutant("mirror_offset_sign", "planar mirror: the reflection matrix's plane offset with the wrong sign",
           "rasterizer/transforms.py", "m[:3, 3] = -2.0 * d * n", "m[:3, 3] = 2.0 * d * n",
           ("tests/rasterizer/test_transforms.py", "tests/rasterizer/test_mirror.py")),
    Mutant("spheremap_m", "sphere map: m = sqrt(…) instead of 2·sqrt(…) (GL_SPHERE_MAP)",
           "rasterizer/techniques/spheremap.py", "m = 2.0 * np.sqrt(", "m = np.sqrt(",
           ("tests/rasterizer/test_spheremap.py",)),
    Mutant("plateaus_size", "plateaus: a rect light's size taken as half its width (a radius)",
           "rasterizer/techniques/plateaus.py", "return float(np.sqrt(light.area))",
           "return float(np.sqrt(light.area)) / 2.0",
           ("tests/rasterizer/test_plateaus.py",)),
    Mutant("pcss_similar_triangles", "PCSS: penumbra width divided by the receiver depth, not the blocker's",
           "rasterizer/techniques/pcss.py", "ratio = max(d_r - d_b, 0.0) / (d_b * d_r) * tex",
           "ratio = max(d_r - d_b, 0.0) / (d_r * d_r) * tex",
           ("tests/rasterizer/test_pcss.py",)),
    Mutant("vsm_chebyshev", "VSM: Chebyshev's bound with (t − μ) instead of (t − μ)² in the denominator",
           "rasterizer/moment_maps.py", "p = var / (var + dt * dt) if var > 0.0 else 0.0",
           "p = var / (var + dt) if var > 0.0 else 0.0",
           ("tests/rasterizer/test_moment_maps.py",)),
    Mutant("msm_bias_target", "MSM: the moment bias mixes towards 0 instead of (½, ½, ½, ½)",
           "rasterizer/moment_maps.py", "b2 = (1.0 - alpha) * b2 + alpha * 0.5",
           "b2 = (1.0 - alpha) * b2",
           ("tests/rasterizer/test_moment_maps.py",)),
    Mutant("moments_blur_clamp", "moment maps: the blur wraps around the face instead of clamping to its edge",
           "rasterizer/moment_maps.py", "acc += rows[min(max(i + k - h, 0), r - 1)]", "acc += rows[(i + k - h) % r]",
           ("tests/rasterizer/test_moment_maps.py",)),
    Mutant("layers_back_sign", "planar_layers: the projection moved from its layer further away instead of back "
           "onto the receiver", "rasterizer/techniques/planar_layers.py", "back[:3, 3] = -delta * n",
           "back[:3, 3] = delta * n", ("tests/rasterizer/test_planar_layers.py",)),
    Mutant("csm_lambda_swap", "csm: the practical split's λ weighting the uniform slices instead of the logarithmic "
           "ones", "rasterizer/techniques/csm.py", "out = split_lambda * log + (1.0 - split_lambda) * uniform",
           "out = split_lambda * uniform + (1.0 - split_lambda) * log", ("tests/rasterizer/test_csm.py",)),
    Mutant("wedge_side_sign", "soft_shadow_volume: a wedge's area added where the occluder lies beyond the edge "
           "instead of where it lies on the light centre's side", "rasterizer/techniques/soft_shadow_volume.py",
           "return (far if (side > 0.0) == (around > 0.0) else -far), True",
           "return (far if (side > 0.0) != (around > 0.0) else -far), True",
           ("tests/rasterizer/test_soft_shadow_volume.py",)),
    Mutant("wedge_reach", "soft_shadow_volume: a wedge's reach below the light bounded by the edge's farther end, not "
           "its nearer", "rasterizer/techniques/soft_shadow_volume.py",
           "near, far = np.minimum(height(a), height(b)), height(box).max()",
           "near, far = np.maximum(height(a), height(b)), height(box).max()",
           ("tests/rasterizer/test_soft_shadow_volume.py",)),
    Mutant("relmse_eps", "metrics: relMSE regularizer 1e-4 instead of 1e-2",
           METRICS, "\nRELMSE_EPS = 1e-2\n", "\nRELMSE_EPS = 1e-4\n",
           ("tests/harness/test_metrics.py",)),
    Mutant("noise_factor", "metrics: within_noise's default factor 20 instead of 2",
           METRICS, "def within_noise(value, noise_floor: float, factor: float = 2.0)",
           "def within_noise(value, noise_floor: float, factor: float = 20.0)",
           ("tests/harness/test_metrics.py",)),
    Mutant("report_acne_colour", "report: acne pixels drawn in the leak colour in the shadow-class picture",
           "reports/images.py", "out[outside & lit & wrong] = ACNE", "out[outside & lit & wrong] = LEAK",
           ("tests/reports/test_report.py",)),
    Mutant("scene_param_component", "scene parameters: a vector component set one place off (.1 sets the z)",
           "scenes/scene_params.py", "    vector[int(key)] = value", "    vector[(int(key) + 1) % len(vector)] = value",
           ("tests/scenes/test_scene_params.py",)),
    Mutant("study_x_of", "studies: a panel's x mapping (a light's direction to its angle) ignored",
           "reports/plots.py", "    if x_of is not None and value is not None:", "    if False:",
           ("tests/reports/test_scene_studies.py",)),
)


# ----------------------------------------------------------------------------- errors


class UsageError(Exception):
    """Bad usage or a stale mutant: printed as one line, exit 2."""


def select(mutants: tuple[Mutant, ...], only: str | None) -> tuple[Mutant, ...]:
    """The mutants named by --only (comma-separated ids, in the list's order), or all."""
    if not only:
        return mutants
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    known = {m.id for m in mutants}
    unknown = [w for w in wanted if w not in known]
    if unknown:
        raise UsageError(f"unknown mutant id {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return tuple(m for m in mutants if m.id in wanted)


def mutated(text: str, m: Mutant) -> str:
    """`text` with m's one replacement; UsageError unless m.find occurs exactly once."""
    count = text.count(m.find)
    if count != 1:
        raise UsageError(f"mutant {m.id}: {m.path}: the text to replace occurs {count} times, expected exactly "
                         f"once (update the mutant): {m.find!r}")
    return text.replace(m.find, m.replace)


def check_mutants(mutants: tuple[Mutant, ...], root: Path) -> None:
    """Every mutant's text is found exactly once in the working tree, and its tests exist."""
    for m in mutants:
        source = root / m.path
        if not source.is_file():
            raise UsageError(f"mutant {m.id}: no file {m.path}")
        mutated(source.read_text(), m)
        for t in m.tests:
            if not (root / t.split("::")[0]).exists():
                raise UsageError(f"mutant {m.id}: no test file {t.split('::')[0]}")


# ----------------------------------------------------------------------------- the copy


def tree_files(root: Path) -> list[str]:
    """Tracked and untracked-but-not-ignored files of the working tree (present ones)."""
    out = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                         capture_output=True, check=True).stdout
    names = sorted({n for n in out.decode().split("\0") if n})
    return [n for n in names if (root / n).is_file() or (root / n).is_symlink()]


def copy_tree(root: Path, dest: Path) -> None:
    """A fresh copy of the working tree at `dest` (modification times kept, so numba's
    cache of an unchanged file stays valid from one copy to the next)."""
    if dest.exists():
        shutil.rmtree(dest)
    for name in tree_files(root):
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, target, follow_symlinks=False)


def apply(dest: Path, m: Mutant) -> None:
    """m's mutation in the copy at `dest` (the file's new modification time makes numba
    recompile its kernels)."""
    path = dest / m.path
    path.write_text(mutated(path.read_text(), m))


def check_imports(python: str, dest: Path, env: dict) -> None:
    """The copy's packages are the ones its python imports (not the editable install's)."""
    code = "import importlib.util as u\n" + "".join(f"print(u.find_spec({p!r}).origin)\n" for p in PACKAGES)
    run = subprocess.run([python, "-c", code], cwd=dest, env=env, capture_output=True, text=True)
    found = run.stdout.split()
    if run.returncode or len(found) != len(PACKAGES) or not all(Path(f).is_relative_to(dest) for f in found):
        raise UsageError(f"the copy's python imports the packages from {found or run.stderr.strip()}, not from {dest}")


# ----------------------------------------------------------------------------- pytest


def environment(cache: Path, numba_dir: Path, dest: Path) -> dict:
    """The tests' environment: this one, with the reference cache, the slot's numba cache
    and the copy first on the import path."""
    env = dict(os.environ, PENUMBRA_CACHE=str(cache), NUMBA_CACHE_DIR=str(numba_dir))
    env["PYTHONPATH"] = os.pathsep.join([str(dest)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return env


def pytest_command(python: str, tests, k: str = "", marker: str = "") -> list[str]:
    """pytest on `tests`, stopping at the first failure, with the short failure summary."""
    cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-rfE", *tests]
    return cmd + (["-k", k] if k else []) + (["-m", marker] if marker else [])


def first_failure(output: str) -> str:
    """The first FAILED / ERROR node id of pytest's short summary ('' if none)."""
    for line in output.splitlines():
        hit = re.match(r"(?:FAILED|ERROR) (\S+)", line)
        if hit:
            return hit.group(1)
    return ""


def run_pytest(cmd: list[str], cwd: Path, env: dict, timeout: float | None) -> tuple[int | None, str, float]:
    """(return code or None on timeout, output, seconds); a timed-out run's process group
    is killed."""
    start = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=timeout)
        return proc.returncode, output, time.monotonic() - start
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        return None, output, time.monotonic() - start
    except BaseException:  # Ctrl-C: the tests run in their own session, stop them too
        os.killpg(proc.pid, signal.SIGKILL)
        raise


def outcome(m: Mutant | None, rc: int | None, output: str, seconds: float) -> Outcome:
    """A run's result from pytest's exit code (None: timed out)."""
    last = (output.strip().splitlines() or [""])[-1]
    if rc is None:
        return Outcome(m, "timeout", first_failure(output) or "(timed out)", seconds, output)
    if rc == 0:
        return Outcome(m, "survived", "", seconds, output)
    if rc in (1, 2):  # tests failed, or collection errors / interrupted
        return Outcome(m, "caught", first_failure(output) or last, seconds, output)
    if rc == 5:
        return Outcome(m, "no tests", "its selection collects no test", seconds, output)
    return Outcome(m, "error", f"pytest exit {rc}: {last}", seconds, output)


# ----------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class Setup:
    """What every run shares: the repository, the work directory (slots), the python,
    the reference cache and the per-mutant timeout."""

    root: Path
    work: Path
    python: str
    cache: Path
    timeout: float


def slot_paths(s: Setup, slot: int) -> tuple[Path, Path]:
    """(copy, numba cache dir) of a job slot: the same paths for every run in the slot."""
    return s.work / f"slot{slot}" / "repo", s.work / f"slot{slot}" / "numba"


def run_mutant(s: Setup, m: Mutant, slot: int) -> Outcome:
    dest, numba_dir = slot_paths(s, slot)
    copy_tree(s.root, dest)
    try:
        apply(dest, m)
    except UsageError as e:
        return Outcome(m, "error", str(e), 0.0)
    env = environment(s.cache, numba_dir, dest)
    rc, output, seconds = run_pytest(pytest_command(s.python, m.tests, m.k, m.marker), dest, env, s.timeout)
    return outcome(m, rc, output, seconds)


def baseline(s: Setup, mutants: tuple[Mutant, ...], timeout: float) -> Outcome:
    """The union of the mutants' test paths on the unmutated copy (slot 0)."""
    dest, numba_dir = slot_paths(s, 0)
    copy_tree(s.root, dest)
    env = environment(s.cache, numba_dir, dest)
    check_imports(s.python, dest, env)
    tests = list(dict.fromkeys(t for m in mutants for t in m.tests))
    rc, output, seconds = run_pytest(pytest_command(s.python, tests), dest, env, timeout)
    return outcome(None, rc, output, seconds)


def run_all(s: Setup, mutants: tuple[Mutant, ...], jobs: int) -> list[Outcome]:
    """Every mutant, `jobs` at a time (each in its own slot); progress on stderr."""
    slots: queue.Queue[int] = queue.Queue()
    for i in range(jobs):
        slots.put(i)

    def one(m: Mutant) -> Outcome:
        slot = slots.get()
        try:
            return run_mutant(s, m, slot)
        finally:
            slots.put(slot)

    done: dict[str, Outcome] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(one, m) for m in mutants]
        for n, future in enumerate(as_completed(futures), 1):
            o = future.result()
            done[o.mutant.id] = o
            print(f"[{n}/{len(mutants)}] {o.mutant.id}: {o.result}{' by ' + o.by if o.by else ''} "
                  f"({o.seconds:.0f} s)", file=sys.stderr, flush=True)
    return [done[m.id] for m in mutants]


# ----------------------------------------------------------------------------- output


def table(rows: list[list[str]]) -> str:
    """Rows as aligned columns (the last one unpadded)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] for r in rows)


def list_table(mutants: tuple[Mutant, ...]) -> str:
    rows = [["ID", "FILE", "TESTS", "DESCRIPTION"]]
    for m in mutants:
        sel = " ".join(m.tests) + (f" -k {m.k!r}" if m.k else "") + (f" -m {m.marker!r}" if m.marker else "")
        rows.append([m.id, m.path, sel, m.description])
    return table(rows)


def result_table(outcomes: list[Outcome]) -> str:
    rows = [["ID", "RESULT", "SECONDS", "CAUGHT BY", "DESCRIPTION"]]
    for o in outcomes:
        rows.append([o.mutant.id, o.result.upper() if o.result != "caught" else o.result, f"{o.seconds:.0f}",
                     o.by or "-", o.mutant.description])
    return table(rows)


# ----------------------------------------------------------------------------- main


def parse_args(argv):
    p = argparse.ArgumentParser(prog="mutants.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--list", action="store_true", help="print the mutants and exit")
    p.add_argument("--only", metavar="ID[,ID]", help="run only these mutants")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="mutants run at once (default 1)")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="seconds per mutant; a timeout counts as caught (default 900)")
    p.add_argument("--baseline-timeout", type=float, default=3600.0, metavar="S",
                   help="seconds for the unmutated baseline (default 3600)")
    p.add_argument("--python", default=str(ROOT / ".venv/bin/python"), help="python with the test tools "
                   "(default: the repository's .venv)")
    p.add_argument("--cache", type=Path, help="PENUMBRA_CACHE for the tests (default: $PENUMBRA_CACHE, else "
                   "~/.cache/penumbra/references)")
    p.add_argument("--workdir", type=Path, help="where the copies and numba caches go (default: a temporary "
                   "directory, removed afterwards; a kept one lets a later run reuse the compiled kernels)")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error("--jobs must be >= 1")
    if args.timeout <= 0 or args.baseline_timeout <= 0:
        p.error("--timeout and --baseline-timeout must be > 0")
    return args


def default_cache() -> Path:
    """The harness's reference cache: $PENUMBRA_CACHE, else ~/.cache/penumbra/references."""
    root = os.environ.get("PENUMBRA_CACHE")
    return Path(root).expanduser() if root else Path.home() / ".cache/penumbra/references"


def run(args, work: Path, mutants: tuple[Mutant, ...]) -> int:
    """Baseline, then the mutants; prints the table; the exit code."""
    s = Setup(ROOT, work, args.python, (args.cache or default_cache()).expanduser(), args.timeout)
    start = time.monotonic()
    print(f"baseline: {len({t for m in mutants for t in m.tests})} test paths, unmutated ...", file=sys.stderr,
          flush=True)
    base = baseline(s, mutants, args.baseline_timeout)
    if base.result != "survived":  # the unmutated tests must pass
        tail = "\n".join(base.output.strip().splitlines()[-15:])
        why = {"caught": "fails", "timeout": "timed out"}.get(base.result, base.result)
        print(f"{tail}\nmutants: error: the baseline (no mutation) {why}: {base.by}; fix the tests (or the "
              f"tree) first", file=sys.stderr)
        return 2
    print(f"baseline: passed ({base.seconds:.0f} s)", file=sys.stderr, flush=True)
    outcomes = run_all(s, mutants, args.jobs)
    print(result_table(outcomes))
    bad = [o for o in outcomes if o.result not in ("caught", "timeout")]
    print(f"\n{len(outcomes) - len(bad)} of {len(outcomes)} mutants caught"
          + (f"; not caught: {', '.join(o.mutant.id for o in bad)}" if bad else "")
          + f" ({time.monotonic() - start:.0f} s with the baseline)")
    return 1 if bad else 0


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        mutants = select(MUTANTS, args.only)
        if args.list:
            print(list_table(mutants))
            return 0
        if not Path(args.python).exists():
            raise UsageError(f"no python at {args.python} (run `make setup`, or give --python)")
        check_mutants(mutants, ROOT)
        if args.workdir:
            args.workdir.mkdir(parents=True, exist_ok=True)
            return run(args, args.workdir.resolve(), mutants)
        with tempfile.TemporaryDirectory(prefix="penumbra-mutants-") as work:
            return run(args, Path(work), mutants)
    except UsageError as e:
        print(f"mutants: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
