"""What the command line imports before it needs it (issue 14): `penumbra --help`, the
`scenes` listing and the one error line for a bad scene file must not load Mitsuba, the
numba kernels, matplotlib, SciPy, colour-science, FLIP or Dask — those take seconds to
import. Each case runs in a fresh interpreter and reads its `sys.modules`; this tests what
is imported, not how long it takes (scripts/bench_startup.py times it)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from clitools import library_toml

ROOT = Path(__file__).resolve().parents[2]

#: Never imported by the cases below (top-level package names).
HEAVY = ("mitsuba", "drjit", "numba", "llvmlite", "matplotlib", "scipy", "colour", "flip_evaluator", "distributed",
         "dask", "trimesh", "OpenEXR", "PIL", "jinja2", "reports")

#: Runs `main(argv)` (or only imports harness.cli when argv is None) and prints the exit
#: code and the top-level packages then in sys.modules.
PROBE = """
import io, json, sys
argv = json.loads(sys.argv[1])
import harness.cli
code = None
if argv is not None:
    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = io.StringIO(), io.StringIO()
    try:
        code = harness.cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    finally:
        sys.stdout, sys.stderr = out, err
print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def imported(argv) -> tuple[object, set]:
    done = subprocess.run([sys.executable, "-c", PROBE, json.dumps(argv)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout.splitlines()[-1])
    return found["code"], set(found["modules"])


def bad_scene(tmp_path: Path) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text('lens = "pinhole"\n' + library_toml("box_on_plane").read_text(encoding="utf-8"), encoding="utf-8")
    return path


def test_importing_the_command_line_loads_nothing_heavy():
    _, modules = imported(None)
    assert not modules & {*HEAVY, "numpy"}, sorted(modules & {*HEAVY, "numpy"})


def test_help_loads_nothing_heavy():
    code, modules = imported(["--help"])
    assert code == 0
    assert not modules & {*HEAVY, "numpy"}, sorted(modules & {*HEAVY, "numpy"})


def test_scenes_listing_loads_only_the_scene_model():
    code, modules = imported(["scenes"])
    assert code == 0
    assert "scenes" in modules
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


@pytest.mark.parametrize("command", ["render", "run", "compare", "tune", "reference"])
def test_bad_scene_file_fails_before_anything_heavy_loads(tmp_path, command):
    bad = bad_scene(tmp_path)
    argv = [command, str(bad)] + (["--out", str(tmp_path / "out.png")] if command == "render" else
                                  ["--out", str(tmp_path / "out")] if command == "run" else [])
    code, modules = imported(argv)
    assert code == 2
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


def test_the_rasterizers_lazy_names_are_what_the_eager_imports_bound():
    """rasterizer/__init__ imports its names on first use; `render` stays the function even
    when the submodule of that name is imported first."""
    code = """
import sys
import rasterizer.geometry
assert "numba" not in sys.modules
import rasterizer.render
from rasterizer import Frame, PassMemo, TechniqueError, registry, render
import rasterizer.render as again
assert callable(render) and again is render and render is rasterizer.render
assert sys.modules["rasterizer.render"].render is render
assert "forward" in registry() and issubclass(TechniqueError, Exception)
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
