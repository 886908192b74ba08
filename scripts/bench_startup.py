#!/usr/bin/env python3
"""Start-up time of the `penumbra` command (issue 14): the wall time of each of

    penumbra --help                              target ≤ 0.3 s
    penumbra scenes                              target ≤ 1 s
    penumbra render BAD.toml --out X.png         target ≤ 0.5 s  (the one error line, exit 2)
    penumbra run BAD.toml --out DIR              target ≤ 0.5 s  (the one error line, exit 2)

as a fresh process, median (and min, max) of --repeats runs each, in turn. BAD.toml is
the library's box_on_plane with one unknown key added. Every run's exit code is checked
(0, 0, 2, 2); a bad-input run must print exactly one `penumbra: error:` line.

    .venv/bin/python scripts/bench_startup.py [--repeats 10] [--json]
    PYTHONPATH=/other/checkout .venv/bin/python scripts/bench_startup.py   # another tree's code

The command is the `penumbra` script beside this interpreter (or `python -m harness`
where there is none; --module forces that). Exit code 1 when a median misses its target
(--no-targets: report only).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY_SCENE = ROOT / "scenes" / "library" / "box_on_plane.toml"

#: (name, arguments after `penumbra`, expected exit code, target median in seconds)
CASES = (
    ("--help", ["--help"], 0, 0.3),
    ("scenes", ["scenes"], 0, 1.0),
    ("render BAD.toml", ["render", "{bad}", "--out", "{tmp}/image.png"], 2, 0.5),
    ("run BAD.toml", ["run", "{bad}", "--out", "{tmp}/run"], 2, 0.5),
)


def command(module: bool) -> list[str]:
    script = Path(sys.executable).with_name("penumbra")
    if not module and script.is_file():
        return [sys.executable, str(script)]
    return [sys.executable, "-m", "harness"]


def bad_scene(folder: Path) -> Path:
    """box_on_plane with an unknown top-level key (meshes are not needed by it)."""
    path = folder / "bad_scene.toml"
    path.write_text('lens = "pinhole"\n' + LIBRARY_SCENE.read_text(encoding="utf-8"), encoding="utf-8")
    return path


def time_once(argv: list[str], expected: int) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != expected:
        sys.exit(f"{' '.join(argv)}: exit code {done.returncode}, expected {expected}\n{done.stderr[-2000:]}")
    if expected == 2:
        lines = done.stderr.splitlines()
        if len(lines) != 1 or not lines[0].startswith("penumbra: error: ") or "Traceback" in done.stderr:
            sys.exit(f"{' '.join(argv)}: expected one error line, got:\n{done.stderr[-2000:]}")
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10, help="runs per command (default 10)")
    parser.add_argument("--module", action="store_true", help="run `python -m harness` instead of the script")
    parser.add_argument("--no-targets", action="store_true", help="report only; exit 0 whatever the times")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    base = command(args.module)
    rows = []
    with tempfile.TemporaryDirectory(prefix="penumbra-startup-") as tmp:
        bad = bad_scene(Path(tmp))
        env_note = os.environ.get("PYTHONPATH")
        for name, tail, expected, target in CASES:
            full = base + [a.format(bad=bad, tmp=tmp) for a in tail]
            time_once(full, expected)  # one untimed run: the file cache, .pyc files
            times = [time_once(full, expected) for _ in range(args.repeats)]
            rows.append({"command": f"penumbra {name}", "median_s": statistics.median(times), "min_s": min(times),
                         "max_s": max(times), "repeats": len(times), "target_s": target})
    missed = [r for r in rows if r["median_s"] > r["target_s"]]
    if args.json:
        print(json.dumps({"rows": rows, "pythonpath": env_note}, indent=2))
    else:
        for r in rows:
            mark = "ok  " if r["median_s"] <= r["target_s"] else "SLOW"
            print(f"{mark} {r['command']:<24} median {r['median_s']:.3f} s  (min {r['min_s']:.3f}, "
                  f"max {r['max_s']:.3f}; target ≤ {r['target_s']:g} s; {r['repeats']} runs)")
    return 1 if missed and not args.no_targets else 0


if __name__ == "__main__":
    sys.exit(main())
