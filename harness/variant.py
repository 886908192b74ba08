"""Which Mitsuba variant renders the ground truth on this machine, and why.

Preference order (docs/conventions.md, "The reference"): ``cuda_ad_rgb`` where a GPU works, else
``llvm_ad_rgb`` with a libLLVM of version 17 or newer, else ``scalar_rgb``;
``PENUMBRA_VARIANT`` overrides. Dr.Jit compiles with whatever libLLVM it loads, and an old
one (Debian's LLVM 15) aborts the whole process with "Cannot select fminimum" on the
first kernel, so every candidate is probed in a subprocess first.

Importing ``drjit`` (``mitsuba`` imports it) loads libLLVM from ``DRJIT_LIBLLVM_PATH`` at
that moment; later changes to the variable have no effect. Nothing here imports either
package except :func:`activate`, which must therefore be the first mitsuba/drjit import of
the process. Each probe costs about 0.3–1 s: call :func:`choose_variant` once per command
and keep the result.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

MIN_LLVM = 17
LLVM_ENV = "DRJIT_LIBLLVM_PATH"
OVERRIDE_ENV = "PENUMBRA_VARIANT"

# Directories searched for libLLVM (glob patterns, in order of preference at equal version).
LLVM_ROOTS = (
    "/usr/lib/llvm-*/lib",
    "/usr/lib/*-linux-gnu",
    "/usr/lib64/llvm*/lib",
    "/usr/lib64",
    "/usr/local/lib",
    "/usr/lib",
)

Roots = Sequence[str | os.PathLike] | None

_NAME = re.compile(r"libLLVM(?:-(?P<dash>\d+)\S*?)?\.so(?:\.(?P<so>\d+)\S*)?")
_DIR = re.compile(r"llvm-?(\d+)(?:\.\d+)*")

# Runs in a fresh interpreter: set the variant, render 8x8 at 1 spp, check the pixels.
_PROBE = """
import sys
import mitsuba as mi
import numpy as np
mi.set_variant(sys.argv[1])
scene = mi.load_dict({
    "type": "scene",
    "integrator": {"type": "path", "max_depth": 2},
    "sensor": {"type": "perspective",
               "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 8, "height": 8},
               "sampler": {"type": "independent", "sample_count": 1}},
    "ball": {"type": "sphere"},
    "sky": {"type": "constant"},
})
image = np.asarray(mi.render(scene))
if image.shape != (8, 8, 3) or not np.isfinite(image).all() or image.mean() <= 0:
    sys.exit(f"probe image is wrong: shape {image.shape}, mean {image.mean()}")
"""


@dataclass(frozen=True)
class VariantChoice:
    """The variant to activate, a one-line reason, and the libLLVM it needs (llvm only)."""

    variant: str
    reason: str
    llvm_path: str | None


def llvm_version(path: str | os.PathLike) -> int | None:
    """LLVM major version of a libLLVM file, from its name (``libLLVM-19.so``,
    ``libLLVM.so.18.1``, ``libLLVM-17git.so``), else from the name of the file a symlink
    resolves to, else from an ``llvm-N``/``llvmN`` directory above it
    (``/usr/lib/llvm-19/lib/libLLVM.so``); None when none of them says."""
    path = Path(path)
    for name in (path.name, Path(os.path.realpath(path)).name):
        match = _NAME.fullmatch(name)
        if match and (match["dash"] or match["so"]):
            return int(match["dash"] or match["so"])
    for part in reversed(path.parent.parts):
        if found := _DIR.fullmatch(part):
            return int(found[1])
    return None


def describe_llvm(path: str) -> str:
    """``libLLVM 19 at /usr/lib/…/libLLVM-19.so`` (the version may be unknown)."""
    return f"libLLVM {llvm_version(path) or '(version unknown)'} at {path}"


def is_libllvm(name: str) -> bool:
    """Whether a file name is the monolithic libLLVM shared library (not libLLVMX86*.so)."""
    return _NAME.fullmatch(name) is not None


def explicit_llvm(environ: Mapping[str, str] = os.environ) -> tuple[str | None, str | None]:
    """``DRJIT_LIBLLVM_PATH`` as (usable path, note): the path when it exists and is not
    known to be older than LLVM 17, otherwise None and a note saying why it is ignored."""
    path = environ.get(LLVM_ENV)
    if not path:
        return None, None
    if not Path(path).is_file():
        return None, f"{LLVM_ENV}={path} does not exist, ignored"
    version = llvm_version(path)
    if version is not None and version < MIN_LLVM:
        return None, f"{LLVM_ENV}={path} is LLVM {version} (< {MIN_LLVM}), ignored"
    return path, None


def default_llvm_roots() -> list[Path]:
    """The existing directories of :data:`LLVM_ROOTS`, globs expanded."""
    dirs: list[Path] = []
    for pattern in LLVM_ROOTS:
        dirs += sorted(Path("/").glob(pattern.lstrip("/")))
    return [d for d in dirs if d.is_dir()]


def _libraries(roots: Iterable[Path]) -> list[Path]:
    """Every libLLVM ≥ 17 under the roots, newest first, then by root order and name;
    one path per real file."""
    found = []
    for index, root in enumerate(roots):
        for path in sorted(Path(root).glob("libLLVM*.so*")):
            version = llvm_version(path)
            if is_libllvm(path.name) and version is not None and version >= MIN_LLVM:
                found.append((-version, index, path.name, path))
    seen: set[str] = set()
    result = []
    for *_, path in sorted(found):
        real = os.path.realpath(path)
        if real not in seen and Path(real).is_file():
            seen.add(real)
            result.append(path)
    return result


def find_llvm(environ: Mapping[str, str] = os.environ, roots: Roots = None) -> list[str]:
    """Candidate libLLVM shared libraries of version ≥ 17: a usable ``DRJIT_LIBLLVM_PATH``
    first (the user chose it), then those found under ``roots`` (default
    :func:`default_llvm_roots`), newest first. Files that resolve to the same library are
    listed once."""
    explicit, _ = explicit_llvm(environ)
    search = default_llvm_roots() if roots is None else [Path(r) for r in roots]
    paths = [explicit] if explicit else []
    for path in _libraries(search):
        if not explicit or os.path.realpath(path) != os.path.realpath(explicit):
            paths.append(str(path))
    return paths


def _summary(output: str) -> str:
    """The telling line of a failed probe's output: an ``LLVM ERROR`` line, else the last one."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    telling = [line for line in lines if line.startswith("LLVM ERROR")] or lines[-1:]
    return telling[0][:200] if telling else ""


def probe(variant: str, llvm_path: str | None, timeout: float = 60, *,
          environ: Mapping[str, str] = os.environ) -> tuple[bool, str]:
    """Render a tiny scene with ``variant`` in a subprocess (``DRJIT_LIBLLVM_PATH`` set to
    ``llvm_path`` when given), so that an abort cannot take this process down. Returns
    (ok, one-line reason)."""
    env = dict(environ)
    if llvm_path:
        env[LLVM_ENV] = llvm_path
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE, variant], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, errors="replace", timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:g} s"
    if done.returncode == 0:
        return True, "ok"
    code = f"exit code {done.returncode}"
    if done.returncode < 0:
        code += f" ({signal.Signals(-done.returncode).name})"
    line = _summary(done.stdout)
    return False, f"{code}: {line}" if line else code


def available_variants() -> tuple[str, ...]:
    """The variants this Mitsuba build offers (what ``mitsuba.variants()`` lists), read
    from the package's generated ``config.py`` so that mitsuba itself is not imported
    (once it is imported, its own list is used: its module then has no search path)."""
    if "mitsuba" in sys.modules:
        return tuple(sys.modules["mitsuba"].variants())
    spec = importlib.util.find_spec("mitsuba")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("mitsuba is not installed")
    config = Path(list(spec.submodule_search_locations)[0]) / "config.py"
    config_spec = importlib.util.spec_from_file_location("_penumbra_mitsuba_config", config)
    module = importlib.util.module_from_spec(config_spec)
    config_spec.loader.exec_module(module)
    return tuple(module.MI_VARIANTS)


def _overridden(name: str, environ: Mapping[str, str], roots: Roots) -> VariantChoice:
    """The choice ``PENUMBRA_VARIANT=name`` asks for (not probed); ValueError if unknown."""
    choices = available_variants()
    if name not in choices:
        raise ValueError(f"{OVERRIDE_ENV}={name!r} is not a Mitsuba variant; "
                         f"choose one of: {', '.join(choices)}")
    reason = f"{name}: set by {OVERRIDE_ENV}"
    if not name.startswith("llvm_"):
        return VariantChoice(name, reason, None)
    candidates = find_llvm(environ, roots)
    if candidates:
        path = candidates[0]
        return VariantChoice(name, f"{reason}; {describe_llvm(path)}", path)
    return VariantChoice(name, f"{reason}; no libLLVM ≥ {MIN_LLVM} found, "
                               "Dr.Jit uses its default", None)


def has_nvidia(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether an NVIDIA driver looks installed: ``nvidia-smi`` on PATH or /dev/nvidia0."""
    on_path = shutil.which("nvidia-smi", path=environ.get("PATH", os.defpath))
    return on_path is not None or Path("/dev/nvidia0").exists()


def _gpu(environ: Mapping[str, str]) -> tuple[bool, str]:
    """(cuda_ad_rgb works, note) — probed only where an NVIDIA driver is present."""
    if not has_nvidia(environ):
        return False, "no NVIDIA GPU"
    ok, why = probe("cuda_ad_rgb", None, environ=environ)
    return (True, "NVIDIA GPU passed the probe") if ok else (
        False, f"NVIDIA GPU present but cuda_ad_rgb failed the probe ({why})")


def _cpu(environ: Mapping[str, str], roots: Roots, gpu_note: str) -> VariantChoice:
    """llvm_ad_rgb with the first libLLVM ≥ 17 that passes the probe, else scalar_rgb."""
    _, ignored = explicit_llvm(environ)
    notes = [ignored] if ignored else []
    failures = []
    for path in find_llvm(environ, roots):
        ok, why = probe("llvm_ad_rgb", path, environ=environ)
        found = describe_llvm(path)
        if ok:
            reason = "; ".join([f"llvm_ad_rgb: {found} passed the probe", *notes, gpu_note])
            return VariantChoice("llvm_ad_rgb", reason, path)
        failures.append(f"{found} failed the probe ({why})")
    why = failures or [f"no libLLVM ≥ {MIN_LLVM} found (LLVM 15 aborts llvm_ad_rgb)"]
    return VariantChoice("scalar_rgb", "; ".join(["scalar_rgb: " + why[0], *why[1:],
                                                  *notes, gpu_note]), None)


def choose_variant(environ: Mapping[str, str] = os.environ, *,
                   llvm_roots: Roots = None) -> VariantChoice:
    """Pick the variant for this machine (see the module docstring); ``llvm_roots`` as
    for :func:`find_llvm`. Raises ValueError with a one-line message when
    ``PENUMBRA_VARIANT`` names no Mitsuba variant."""
    override = environ.get(OVERRIDE_ENV)
    if override:
        return _overridden(override, environ, llvm_roots)
    gpu_ok, gpu_note = _gpu(environ)
    if gpu_ok:
        return VariantChoice("cuda_ad_rgb", f"cuda_ad_rgb: {gpu_note}", None)
    return _cpu(environ, llvm_roots, gpu_note)


def activate(choice: VariantChoice) -> ModuleType:
    """Point Dr.Jit at the chosen libLLVM, import mitsuba and set the variant; returns the
    ``mitsuba`` module. Must run before any other mitsuba or drjit import in the process:
    libLLVM is loaded when drjit is imported. Raises RuntimeError if drjit was already
    imported with a different ``DRJIT_LIBLLVM_PATH``."""
    if choice.llvm_path:
        if "drjit" in sys.modules and os.environ.get(LLVM_ENV) != choice.llvm_path:
            raise RuntimeError(f"drjit was imported before activate(); it cannot switch to "
                               f"libLLVM at {choice.llvm_path}")
        os.environ[LLVM_ENV] = choice.llvm_path
    import mitsuba as mi

    mi.set_variant(choice.variant)
    return mi


class DeferredMitsuba:
    """Stands in for the ``mitsuba`` module of a VariantChoice until something needs it:
    :meth:`variant` and ``__version__`` — all a cache key needs — answer without importing
    it; any other attribute activates the choice (:func:`activate`) and is the module's.
    A worker whose ground truth is all in the cache so never loads Mitsuba, Dr.Jit and
    libLLVM (about half a second and 100 MB a process). ``__version__`` is the installed
    distribution's version until then, as the client names the ground truth
    (harness.ground_truth.client_variant)."""

    def __init__(self, choice: VariantChoice):
        self._choice = choice
        self._module: ModuleType | None = None

    def module(self) -> ModuleType:
        """The activated ``mitsuba`` module (activating it the first time)."""
        if self._module is None:
            self._module = activate(self._choice)
        return self._module

    def variant(self) -> str:
        return self._choice.variant if self._module is None else self._module.variant()

    @property
    def __version__(self) -> str:
        if self._module is None:
            return importlib.metadata.version("mitsuba")
        return mitsuba_version(self._module)

    def __getattr__(self, name: str):
        if name.startswith("_"):  # our own slots before __init__ (copy, pickle) and dunder probes
            raise AttributeError(name)
        return getattr(self.module(), name)


def mitsuba_version(mi) -> str:
    """The version of an imported ``mitsuba`` module, as cache keys name it."""
    return str(getattr(mi, "__version__", "unknown"))


def doctor_info(choice: VariantChoice) -> dict:
    """What ``penumbra doctor`` reports about the renderer set-up (imports no mitsuba)."""
    import numba

    return {
        "variant": choice.variant,
        "reason": choice.reason,
        "llvm_path": choice.llvm_path,
        "mitsuba_version": importlib.metadata.version("mitsuba"),
        "drjit_version": importlib.metadata.version("drjit"),
        "numba_threads": numba.get_num_threads(),
    }
