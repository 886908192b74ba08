"""Which pixels a metric counts (harness.regions) and the records' region metrics:
shadows that cannot show, visible emitters, planar mirrors, per-object errors."""
from __future__ import annotations

import numpy as np
import pytest
from scenefiles import write_floor_box

from harness import regions
from harness.cache import ReferenceCache
from harness.compare import compare
from harness.reference import ReferenceSettings
from scenes import load

POINT = 'type = "point"\nposition = [1, 4, 1]\nintensity = [20, 20, 20]'
RECT = 'type = "rect"\nposition = [0, 2.2, -1.8]\nu = [1.2, 0, 0]\nv = [0, 0.85, 0.85]\nradiance = [8, 8, 8]'


def scene_file(tmp_path, name, light=POINT, floor_albedo="[0.8, 0.8, 0.8]", floor_mirror="[0, 0, 0]", size=48):
    """A floor and a 1 m box floating 0.5 m above it (scenefiles.write_floor_box), loaded."""
    return load(write_floor_box(tmp_path / f"{name}.toml", name, light, size=size, floor_albedo=floor_albedo,
                                floor_mirror=floor_mirror))


def flat_hits(scene, object_id, normal=(0.0, 1.0, 0.0)):
    """Oracle-like arrays for a floor at y = 0 seen at every pixel (a 2×3 grid of points)."""
    h, w = object_id.shape
    xs = np.linspace(-1, 1, w)
    pos = np.zeros((h, w, 3), np.float32)
    pos[..., 0] = xs[None, :]
    pos[..., 2] = np.linspace(-1, 1, h)[:, None]
    return pos, np.broadcast_to(np.asarray(normal, np.float32), (h, w, 3)).copy()


def test_a_black_floor_shows_no_shadow(tmp_path):
    black = scene_file(tmp_path, "black", floor_albedo="[0, 0, 0]", floor_mirror="[0.9, 0.9, 0.9]")
    grey = scene_file(tmp_path, "grey")
    ids = np.zeros((2, 3), np.int32)
    pos, nrm = flat_hits(grey, ids)
    assert regions.light_shows_at(grey, ids, pos, nrm).all()
    assert not regions.light_shows_at(black, ids, pos, nrm).any()
    # facing away from the light (normal down) or from the eye: nothing to show either
    _, down = flat_hits(grey, ids, (0.0, -1.0, 0.0))
    assert not regions.light_shows_at(grey, ids, pos, down).any()
    # no object at all: nothing
    assert not regions.light_shows_at(grey, np.full((2, 3), -1, np.int32), pos, nrm).any()


def test_a_spot_lights_only_its_cone(tmp_path):
    spot = 'type = "spot"\nposition = [0, 3, 0]\ndirection = [0, -1, 0]\ncutoff_angle = 10\nbeam_width = 8\n' \
           'intensity = [20, 20, 20]'
    scene = scene_file(tmp_path, "spot", light=spot)
    ids = np.zeros((1, 5), np.int32)
    pos = np.zeros((1, 5, 3), np.float32)
    pos[0, :, 0] = [-2.0, -0.3, 0.0, 0.3, 2.0]  # tan(10°)·3 = 0.53: the middle three are inside
    nrm = np.broadcast_to(np.float32([0, 1, 0]), (1, 5, 3)).copy()
    assert regions.light_shows_at(scene, ids, pos, nrm)[0, 0].tolist() == [False, True, True, True, False]


def test_emitters_mirrors_and_objects():
    scene = load("two_mirrors", width=8, height=8)
    ids = np.array([[-1, 0, 1], [2, 3, len(scene.objects)]], np.int32)
    assert regions.emitter_pixels(scene, ids).tolist() == [[False, False, False], [False, False, True]]
    names = [o.name for o in scene.objects]
    mirror = regions.planar_mirror_pixels(scene, ids)
    assert [names[i] for i in ids[mirror]] == ["mirror_left", "mirror_right"]
    assert set(regions.object_pixels(scene, ids)) == {names[0], names[1], names[2], names[3]}
    env = load("env_mirrors", width=8, height=8)
    assert regions.emitter_pixels(env, np.array([[-1, 0]], np.int32)).tolist() == [[True, False]]


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


SETTINGS = ReferenceSettings(spp=16, seeds=2, area_samples=16)


@pytest.mark.mitsuba
def test_a_shadow_on_a_black_mirror_floor_is_neither_acne_nor_leak(mi, tmp_path):
    """The shadow techniques do not shadow a mirror receiver; no one can see that shadow,
    so it must not score leak_rate 1 (as it did)."""
    scene = scene_file(tmp_path, "black", floor_albedo="[0, 0, 0]", floor_mirror="[0.9, 0.9, 0.9]")
    record, *_ = compare(mi, scene, scene.name, "shadow_map", {"bias": 0.002}, "phong", SETTINGS,
                         ReferenceCache(tmp_path / "c"))
    assert record["metrics"]["leak_rate"] in (None, 0.0)
    assert record["metrics"]["leak_mae"] in (None, 0.0)


@pytest.mark.mitsuba
def test_visible_emitters_do_not_decide_the_image_metrics(mi, tmp_path):
    """A rect light in view: its pixels are left out of relmse, psnr and flip (the record
    says how many), so PSNR's peak is the brightest lit surface, not the lamp; and
    forward (no shadows) scores far below multi_light."""
    from harness import metrics

    scene = scene_file(tmp_path, "lamp", light=RECT, size=64)
    cache = ReferenceCache(tmp_path / "c")
    fwd, frame, ref, orc = compare(mi, scene, scene.name, "forward", {}, "phong", SETTINGS, cache)
    soft, *_ = compare(mi, scene, scene.name, "multi_light", {"samples": 64}, "phong", SETTINGS, cache)
    lamp = orc.object_id >= len(scene.objects)
    assert fwd["regions"]["emitter_pixels"] == soft["regions"]["emitter_pixels"] == lamp.sum() > 50
    assert fwd["regions"]["pixels"] + fwd["regions"]["emitter_pixels"] == 64 * 64
    assert fwd["metrics"]["psnr"] == pytest.approx(metrics.psnr(frame.color, ref.mean, ~lamp).value)
    assert fwd["metrics"]["relmse"] == pytest.approx(metrics.relmse(frame.color, ref.mean, ~lamp).value)
    # with the lamp counted, its radiance would set the peak: PSNR 10+ dB higher for everyone
    assert metrics.psnr(frame.color, ref.mean).value > fwd["metrics"]["psnr"] + 10
    assert soft["metrics"]["psnr"] > fwd["metrics"]["psnr"] + 3, (soft["metrics"]["psnr"], fwd["metrics"]["psnr"])
    assert soft["metrics"]["relmse"] < 0.5 * fwd["metrics"]["relmse"]


@pytest.mark.mitsuba
def test_records_break_the_error_down_by_object(mi, tmp_path):
    scene = scene_file(tmp_path, "grey")
    record, *_ = compare(mi, scene, scene.name, "forward", {}, "phong", SETTINGS, ReferenceCache(tmp_path / "c"))
    by_object = record["relmse_by_object"]
    assert set(by_object) == {"floor", "box"}
    # forward draws no shadow: the floor (where the box's shadow falls) carries the error
    assert by_object["floor"] > 10 * by_object["box"]


@pytest.mark.mitsuba
def test_a_mirror_depth_sweep_shares_one_reference_and_converges_where_shadows_do_not_matter(mi, tmp_path):
    """Every depth is measured against one reference (the deepest recursion's); over the
    mirror pixels whose reflection ends on a lit surface the error falls strictly with
    depth. (Over all mirror pixels it does not: `mirror` draws no shadows in its
    reflected worlds, and each level adds reflected floor that the mirrors shadow.)"""
    scene = load("two_mirrors", width=64, height=64)
    cache = ReferenceCache(tmp_path / "c")
    records = [compare(mi, scene, scene.name, "mirror", {"depth": d}, "phong", SETTINGS, cache)[0] for d in (1, 2, 3, 4)]
    assert len({r["reference"]["key"] for r in records}) == 1
    assert records[0]["reference"]["integrator"]["max_depth"] == 10
    if not mi.variant().startswith("scalar"):
        assert records[0]["reference"]["pixel_sampling"] == "centre"
        assert records[0]["reference"]["transport"] == "direct light at the end of mirror chains"
    lit = [r["metrics"]["mirror_lit_relmse"] for r in records]
    assert all(a > b for a, b in zip(lit, lit[1:])), lit
    assert lit[-1] < 0.25 * lit[0], lit
    assert all(r["metrics"]["mirror_relmse"] >= r["metrics"]["mirror_lit_relmse"] for r in records)


@pytest.mark.mitsuba
def test_pcf_partial_darkening_shows_in_acne_mae(mi, tmp_path):
    """box_on_plane at its tuned bias: a 7×7 PCF kernel darkens a wedge of the lit floor
    (and the box's lit face) partly — acne_rate stays 0, acne_mae sees it."""
    scene = load("box_on_plane", width=128, height=128)
    cache = ReferenceCache(tmp_path / "c")
    base = {"bias": 0.00115, "normal_offset": 0.25}
    one, seven = (compare(mi, scene, scene.name, "shadow_map", {**base, "pcf": k}, "phong", SETTINGS, cache)[0]
                  for k in (1, 7))
    assert seven["metrics"]["acne_rate"] < 0.005
    assert seven["metrics"]["acne_mae"] >= max(0.01, 5 * one["metrics"]["acne_mae"]), (one["metrics"], seven["metrics"])
