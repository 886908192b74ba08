"""The real entry points, in fresh processes: `python -m harness` and the installed
`penumbra` console script. Exit codes and stderr as a user sees them."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rasterizer
import scenes
from clitools import library_toml, listing, mutate, read_exr, read_png
from harness.images import exposed

REPO = Path(__file__).resolve().parents[2]
CONSOLE_SCRIPT = Path(sys.executable).with_name("penumbra")

ENTRY_POINTS = {
    "python-m-harness": [sys.executable, "-m", "harness"],
    "console-script": [str(CONSOLE_SCRIPT)],
}


def _run(entry, *args, cwd):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return subprocess.run([*ENTRY_POINTS[entry], *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _one_error_line(proc):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("penumbra: error: ")
    assert "Traceback" not in proc.stderr
    return lines[0]


def test_console_script_is_installed():
    assert CONSOLE_SCRIPT.is_file(), f"{CONSOLE_SCRIPT}: install the package (pip install -e .)"
    assert os.access(CONSOLE_SCRIPT, os.X_OK)


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_good_render(entry, tmp_path):
    """A relative --out resolves against the working directory; rc 0, JSON on stdout,
    a PNG of the requested size equal to the sRGB encoding of the in-process frame."""
    proc = _run(entry, "render", "box_on_plane", "--width", 24, "--height", 16, "--out", "img/a.png", "--json",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    result = json.loads(proc.stdout)
    assert result["out"] == "img/a.png"
    assert result["time_s"]["total"] > 0
    assert {p["status"] for p in result["passes"]} <= {"ran", "reused", "skipped"}
    fmt, mode, size, _, px = read_png(tmp_path / "img" / "a.png")
    assert (fmt, mode, size) == ("PNG", "RGB", (24, 16))
    frame = rasterizer.render(scenes.load("box_on_plane", 24, 16))
    np.testing.assert_array_equal(px, exposed(frame.color))
    assert listing(tmp_path) == ["img", "img/a.png"]


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_bad_scene_file(entry, tmp_path):
    bad = mutate(library_toml("box_on_plane"), tmp_path / "bad.toml",
                 b"size = [1.0, 1.0, 1.0]", b"size = [1.0, -1.0, 1.0]")
    proc = _run(entry, "render", bad, "--out", "a.exr", cwd=tmp_path)
    line = _one_error_line(proc)
    assert str(bad) in line and "objects[1].size" in line
    assert listing(tmp_path) == ["bad.toml"]


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_bad_parameter_value(entry, tmp_path):
    proc = _run(entry, "render", "box_on_plane", "--param", "area_samples=abc", "--out", "a.png", cwd=tmp_path)
    assert "area_samples" in _one_error_line(proc)
    assert listing(tmp_path) == []


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_unknown_command(entry, tmp_path):
    assert "frobnicate" in _one_error_line(_run(entry, "frobnicate", cwd=tmp_path))


def test_scenes_json_in_subprocess(tmp_path):
    proc = _run("console-script", "scenes", "--json", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == ""
    assert [r["name"] for r in json.loads(proc.stdout)] == [n for n, _ in scenes.library()]


def test_exr_from_subprocess_equals_in_process_frame(tmp_path):
    proc = _run("python-m-harness", "render", "env_checker", "--width", 20, "--height", 20, "--out", "a.exr",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("wrote a.exr")
    np.testing.assert_array_equal(read_exr(tmp_path / "a.exr"),
                                  rasterizer.render(scenes.load("env_checker", 20, 20)).color)


@pytest.mark.parametrize("args", [("scenes",), ("run", "--list")])
def test_a_reader_that_stops_early_gets_no_traceback(args):
    """`penumbra scenes | head -1`: the pipe is closed before penumbra writes (here: at
    once), which must end quietly, exit 0, no BrokenPipeError traceback."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "harness", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader is gone before the first line
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
