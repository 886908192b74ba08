"""`penumbra bench raster`: one row per (case, mode) with the documented keys."""
import contextlib
import io
import json
import math

import pytest

from harness import cli
from harness.bench import CASES, MODES

RES = 64
KEYS = {"case": str, "mode": str, "res": int, "ms_median": float, "fragments_per_s": float, "threads": int}


@pytest.fixture(scope="module")
def rows():
    """The full benchmark, kept small (64², 2 repeats), run once for this module."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["bench", "raster", "--res", str(RES), "--repeats", "2", "--json"])
    assert rc == 0 and err.getvalue() == "", err.getvalue()
    return json.loads(out.getvalue())  # stdout holds nothing but the JSON list


def test_cases_and_modes():
    assert CASES == ("quad", "sphere20k", "grid200k")
    assert MODES == ("depth", "shaded")


def test_one_row_per_case_and_mode(rows):
    assert isinstance(rows, list)
    assert [(r["case"], r["mode"]) for r in rows] == [(c, m) for c in CASES for m in MODES]


def test_row_keys_and_types(rows):
    for r in rows:
        for key, kind in KEYS.items():
            assert key in r, (key, r)
            assert type(r[key]) is kind, (key, r[key])
        assert r["res"] == RES
        assert r["threads"] >= 1
        assert math.isfinite(r["ms_median"]) and r["ms_median"] > 0.0
        assert math.isfinite(r["fragments_per_s"]) and r["fragments_per_s"] > 0.0
        assert isinstance(r["fragments"], int) and r["fragments"] > 0
        # the rate is the fragment count over the median frame time
        assert r["fragments_per_s"] == pytest.approx(r["fragments"] / (r["ms_median"] / 1e3), rel=1e-9)
        assert r["repeats"] == 2
        assert r["ms_min"] <= r["ms_median"]


def test_triangle_counts(rows):
    tris = {r["case"]: r["triangles"] for r in rows}
    assert tris == {"quad": 2, "sphere20k": 20480, "grid200k": 200978}


def test_screen_covering_cases_cover_every_pixel_once(rows):
    """The quad (and the 200k-triangle grid, whose shared edges must neither drop nor
    double pixels) cover the whole screen exactly once in depth mode: fragments == res²."""
    by = {(r["case"], r["mode"]): r for r in rows}
    assert by["quad", "depth"]["fragments"] == RES * RES
    assert by["quad", "shaded"]["fragments"] == RES * RES
    assert by["grid200k", "depth"]["fragments"] == RES * RES


def test_sphere_covers_part_of_the_screen(rows):
    by = {(r["case"], r["mode"]): r for r in rows}
    # ~80 % of the height: a disc of radius ~0.4·res, well inside the frame
    frags = by["sphere20k", "depth"]["fragments"]
    assert 0.25 * RES * RES < frags < 0.75 * RES * RES


def test_case_restricts_and_text_output(penumbra):
    r = penumbra("bench", "raster", "--res", 32, "--repeats", 1, "--case", "quad")
    assert r.rc == 0 and r.err == ""
    lines = r.out.splitlines()
    assert len(lines) == len(MODES)
    for line, mode in zip(lines, MODES):
        assert line.split()[:2] == ["quad", mode]
        assert "Mfrag/s" in line and "32²" in line


def test_case_repeatable_json(penumbra):
    r = penumbra("bench", "raster", "--res", 16, "--repeats", 1, "--case", "quad", "--case", "sphere20k", "--json")
    assert r.rc == 0 and r.err == ""
    rows = r.json()
    assert [(x["case"], x["mode"]) for x in rows] == [(c, m) for c in ("quad", "sphere20k") for m in MODES]
    assert rows[0]["fragments"] == 16 * 16


def _canned_techniques(res, repeats=5, progress=None):
    """bench_techniques' rows at made-up times, rendering nothing."""
    times = {"cubemap": 14.0, "forward": 10.0, "multi_light": 150.0, "planar": 25.0, "pcss": 30.0}
    rows = [{"case": c, "scene": "box_on_plane", "res": res, "params": {}, "ms_median": t, "repeats": repeats}
            for c, t in times.items()]
    rows.append({"case": "shadow_map bias sweep ×32", "scene": "grazing_light", "res": res, "params": {},
                 "ms_median": 40.0, "single_render_ms": 20.0, "ratio": 2.0, "repeats": repeats})
    return rows


def test_techniques_relative_to_forward(penumbra, monkeypatch):
    """Each technique's time over forward's, with the issue's target where it has one
    (also without --peer); the bias sweep keeps its own ratio."""
    from harness import bench

    monkeypatch.setattr(bench, "bench_techniques", _canned_techniques)
    r = penumbra("bench", "techniques", "--repeats", 1, "--json")
    assert r.rc == 0 and r.err == ""
    by = {x["case"]: x for x in r.json()}
    assert [by[c]["rel_forward"] for c in ("cubemap", "forward", "multi_light", "planar", "pcss")] == \
        pytest.approx([1.4, 1.0, 15.0, 2.5, 3.0])
    assert by["cubemap"]["target_rel_forward"] == 1.5 and by["multi_light"]["target_rel_forward"] == 20.0
    assert by["planar"]["target_rel_forward"] == 2.0
    assert "target_rel_forward" not in by["pcss"] and "target_rel_forward" not in by["forward"]
    assert "rel_forward" not in by["shadow_map bias sweep ×32"]
    assert by["cubemap"]["res"] == 512  # bench techniques' own default size
    for res in (1024, 256):  # a size given is the size used, 1024 (bench raster's default) too
        r = penumbra("bench", "techniques", "--repeats", 1, "--res", res, "--json")
        assert r.rc == 0 and {x["res"] for x in r.json()} == {res}

    r = penumbra("bench", "techniques", "--repeats", 1)
    assert r.rc == 0 and r.err == ""
    lines = {line.split()[0]: line for line in r.out.splitlines()}
    assert "1.40× forward  (target ≤ 1.5×: met)" in lines["cubemap"]
    assert "2.50× forward  (target ≤ 2×: missed)" in lines["planar"]
    assert "15.00× forward  (target ≤ 20×: met)" in lines["multi_light"]
    assert lines["pcss"].endswith("3.00× forward")
    assert "(2.00× one render of 20.0 ms)" in lines["shadow_map"]


def test_techniques_repeats_must_be_positive(penumbra):
    r = penumbra("bench", "techniques", "--repeats", 0)
    assert r.rc == 2 and "--repeats" in r.err


@pytest.mark.slow
@pytest.mark.mitsuba
def test_bench_suite_rounds_measure_cold_flip_and_warm_runs():
    """bench suite's three runs on one quick scene: the cold run evaluates FLIP maps, the
    run with only them cached evaluates none (every one read back: the renders are
    deterministic), and every run samples the peak memory of the run's process and its
    workers."""
    from harness.bench_suite import bench_suite

    seen = []
    result = bench_suite(jobs=2, repeats=1, progress=lambda k, name, run: seen.append(name),
                         targets=("box_on_plane", "--quick"))
    assert seen == ["cold", "cold_flip_cached", "warm"]
    (row,) = result["rounds"]
    cold, cached, warm = row["cold"]["flip_maps"], row["cold_flip_cached"]["flip_maps"], row["warm"]["flip_maps"]
    assert cold["ran"] > 0  # (an image equal to another technique's is read back even here)
    assert cached == warm == {"ran": 0, "reused": cold["ran"] + cold["reused"]}
    for run in row.values():
        assert run["wall_s"] > 0
        assert run["processes"].get("main") == 1 and run["processes"].get("worker", 0) >= 2
        assert 50 < run["peaks_mb"]["main"] < 4000 and 50 < run["peaks_mb"]["worker"] < 4000
    assert result["cold_s"] == row["cold"]["wall_s"] and result["warm_s"] == row["warm"]["wall_s"]
    share = 1 - row["cold_flip_cached"]["wall_s"] / row["cold"]["wall_s"]
    assert result["flip_share"] == pytest.approx(max(0.0, share))


def test_bench_jobs_only_for_the_suite(penumbra):
    r = penumbra("bench", "raster", "--jobs", "2")
    assert r.rc == 2 and "--jobs: only for bench suite" in r.err
