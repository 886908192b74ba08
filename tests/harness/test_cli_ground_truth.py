"""`penumbra doctor | reference | compare | cache`: the ground-truth commands."""
from __future__ import annotations

import json

import pytest

from clitools import assert_user_error

pytestmark = pytest.mark.mitsuba

SMALL = ("--width", "64", "--height", "64", "--spp", "8", "--seeds", "2", "--area-samples", "4")


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("PENUMBRA_VARIANT", raising=False)


def test_doctor_json_names_the_variant_and_why(penumbra):
    info = penumbra("doctor", "--json").json()
    assert set(info) == {"variant", "reason", "llvm_path", "mitsuba_version", "drjit_version", "numba_threads"}
    assert info["variant"] in ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
    assert info["reason"].startswith(info["variant"])
    assert info["numba_threads"] >= 1


def test_reference_json_and_a_second_call_is_cached(penumbra, tmp_path):
    first = penumbra("reference", "area_light", *SMALL, "--json")  # an area light: a noisy reference
    assert first.rc == 0, first.err
    a = first.json()
    assert set(a) == {"path", "variance_path", "cached", "time_s", "variant", "spp", "noise_floor"}
    assert not a["cached"] and a["spp"] == 8 and a["noise_floor"] > 0
    assert a["path"].startswith(str(tmp_path / "cache"))
    b = penumbra("reference", "area_light", *SMALL, "--json").json()
    assert b["cached"] and b["path"] == a["path"]
    info = penumbra("cache", "info", "--json").json()
    assert info["entries"] == 1 and info["bytes"] > 0
    assert penumbra("cache", "clear", "--json").json()["removed"] == 1
    assert penumbra("cache", "info", "--json").json()["entries"] == 0


def test_compare_prints_one_record_with_the_metrics_that_apply(penumbra):
    result = penumbra("compare", "box_on_plane", "--technique", "forward", *SMALL, "--json")
    assert result.rc == 0, result.err
    record = json.loads(result.out)  # strict JSON: no NaN
    assert {"scene", "technique", "params", "metrics", "time_s", "passes", "reference"} <= set(record)
    assert record["scene"] == "box_on_plane" and record["technique"] == "forward"
    metrics = record["metrics"]
    for name in ("relmse", "flip", "psnr", "acne_rate", "leak_rate", "edge_error", "noise_floor"):
        assert name in metrics
    # forward draws no shadows: nothing is darkened, every shadowed pixel is lit.
    assert metrics["acne_rate"] == 0.0 and metrics["leak_rate"] == 1.0
    assert "within_noise" in metrics and "relmse" in metrics["within_noise"]
    skipped = {p["name"]: p["reason"] for p in record["passes"] if p["status"] == "skipped"}
    assert "metrics:soft_shadow" in skipped and "metrics:environment" in skipped
    assert record["time_s"]["total"] > 0
    assert record["reference"]["spp"] == 8 and not record["reference"]["cached"]
    again = penumbra("compare", "box_on_plane", *SMALL, "--json").json()
    assert again["reference"]["cached"] and again["reference"]["oracles_cached"]
    assert again["metrics"] == metrics


def test_compare_out_writes_the_pictures_and_their_numbers(penumbra, tmp_path):
    """compare --out DIR: the technique image and the reference (EXR and PNG), the
    |test − reference| luminance, the FLIP map (EXR, and PNG in false colour) and the
    shadow classes; the EXRs hold the numbers the record's metrics came from."""
    import numpy as np
    from PIL import Image

    from scenes.files import read_exr

    out = tmp_path / "pictures"
    r = penumbra("compare", "box_on_plane", "--technique", "shadow_map", *SMALL, "--out", out, "--json")
    assert r.rc == 0, r.err
    record = r.json()
    names = {"image", "reference", "abs_error", "flip", "shadow", "visibility"}
    assert {p.name for p in out.iterdir()} == {f"{n}.exr" for n in names} | {
        f"{n}.png" for n in ("image", "reference", "abs_error", "flip", "shadow_classes")}
    image, ref = read_exr(out / "image.exr"), read_exr(out / "reference.exr")
    assert image.shape == ref.shape == (64, 64, 3)
    lum = np.array([0.2126, 0.7152, 0.0722], np.float32)
    assert np.allclose(read_exr(out / "abs_error.exr"), np.abs(image @ lum - ref @ lum), atol=1e-5)
    flip = read_exr(out / "flip.exr")
    assert flip.shape == (64, 64) and 0.0 <= flip.min() and flip.max() <= 1.0 and flip.max() > 0
    assert {Image.open(out / f"{n}.png").size for n in ("image", "abs_error", "flip", "shadow_classes")} == {(64, 64)}
    shadow, vis = read_exr(out / "shadow.exr"), read_exr(out / "visibility.exr")
    assert shadow.shape == vis.shape == (64, 64) and set(np.unique(vis)) <= {0.0, 1.0}
    assert record["metrics"]["relmse"] > 0
    again = penumbra("compare", "box_on_plane", "--technique", "forward", *SMALL, "--out", out)
    assert again.rc == 0 and f"pictures in {out}" in again.out
    assert not np.array_equal(read_exr(out / "image.exr"), image)  # forward draws no shadows: rewritten


def test_compare_out_must_be_a_folder(penumbra, tmp_path):
    (tmp_path / "file").write_text("x")
    assert_user_error(penumbra("compare", "box_on_plane", *SMALL, "--out", tmp_path / "file"), "--out", "folder")


def test_compare_area_light_scene_has_soft_shadow_metrics(penumbra):
    record = penumbra("compare", "area_light", *SMALL, "--json").json()
    for name in ("penumbra_mae", "penumbra_rmse", "umbra_error", "lit_error"):
        assert name in record["metrics"]
    assert record["metrics"]["umbra_error"] > 0.5  # forward lights the umbra fully
    assert any(p["name"] == "metrics:hard_shadow" and p["status"] == "skipped" for p in record["passes"])


@pytest.mark.parametrize(
    "args, mentions",
    [
        (("compare", "box_on_plane", "--technique", "nope"), ("unknown technique",)),
        (("compare", "box_on_plane", "--param", "bogus=1"), ("unknown parameter 'bogus'",)),
        (("reference", "box_on_plane", "--spp", "0"), ("--spp",)),
        (("reference", "box_on_plane", "--seeds", "1"), ("--seeds",)),
        (("reference", "no_such_scene"), ("no_such_scene",)),
        (("reference", "box_on_plane", "--width", "0"), ("--width",)),
        (("cache", "frob"), ("cache",)),
    ],
)
def test_ground_truth_mistakes_are_one_line(penumbra, args, mentions):
    assert_user_error(penumbra(*args), *mentions)


def test_unknown_variant_override_is_one_line(penumbra, monkeypatch):
    monkeypatch.setenv("PENUMBRA_VARIANT", "bogus_variant")
    assert_user_error(penumbra("doctor"), "bogus_variant")


def test_scalar_fallback_gives_the_same_record_shape(tmp_path):
    """Where no libLLVM ≥ 17 exists, Mitsuba runs as scalar_rgb: the whole chain still works
    (one ray at a time in the oracles)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PENUMBRA_VARIANT="scalar_rgb", PENUMBRA_CACHE=str(tmp_path / "cache"))
    done = subprocess.run(
        [sys.executable, "-m", "harness", "compare", "box_on_plane", "--width", "32", "--height", "32",
         "--spp", "4", "--seeds", "2", "--json"],
        capture_output=True, text=True, env=env, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert record["reference"]["variant"] == "scalar_rgb"
    assert record["metrics"]["acne_rate"] == 0.0
    # scalar variants cannot trace pixel centres at speed: the record says what it got instead
    assert record["reference"]["pixel_sampling"] == "area" and record["reference"]["transport"].startswith("path")


def test_a_multi_light_record_lists_only_its_inner_techniques_parameters(penumbra):
    from rasterizer.techniques.multi_light import MAP_KEYS, VOLUME_KEYS

    record = penumbra("compare", "area_light", "--technique", "multi_light", "--param", "samples=4", *SMALL,
                      "--json").json()
    assert record["params"]["inner"] == "shadow_volume" and set(VOLUME_KEYS) <= set(record["params"])
    assert not set(MAP_KEYS) & set(record["params"]) and "resolution" not in record["params"]
