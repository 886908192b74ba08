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
