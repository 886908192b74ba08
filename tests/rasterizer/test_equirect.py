"""`equirect`: direct lat-long lookup along R — bit-exact with the shared sampler, and
at float precision of the exact-direction oracle (128²)."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

import scenes
from rasterizer import render
from rasterizer.frame import PassLog
from rasterizer.passes import camera_pass, lit, prepare, surface
from rasterizer.reflect import mirror_fragments, reflection_vectors
from rasterizer.techniques import TechniqueError, get
from rasterizer.texture_sampling import sample_equirect

SIZE = 128


def fragments_of(scene):
    log = PassLog()
    v = prepare(scene, log)
    _, vis = camera_pass(v, log)
    return v, surface(v, vis, "phong", log)


# ----------------------------------------------------------------------------- no Mitsuba


@pytest.mark.parametrize("per", ["pixel", "vertex"])
def test_reflected_is_the_equirect_sample_along_R(per):
    scene = scenes.load("env_checker", 64, 64)
    frame = render(scene, "equirect", {"per": per})
    v, s = fragments_of(scene)
    mask = mirror_fragments(v, s)
    expected = sample_equirect(scene.environment.image, reflection_vectors(v, s, per)[mask])
    flat = frame.reflected.reshape(-1, 3)
    np.testing.assert_array_equal(flat[s.frags.pixels[mask]], expected)
    others = np.ones(len(flat), bool)
    others[s.frags.pixels[mask]] = False
    assert (flat[others] == 0).all()
    # Colour = Phong terms + mirror reflectance × the environment.
    color = frame.color.reshape(-1, 3)[s.frags.pixels[mask]]
    np.testing.assert_allclose(color, lit(s)[mask] + 1.0 * expected, rtol=1e-6)
    assert [p["status"] for p in frame.passes if p["name"] == "envmap"] == ["ran"]


def test_per_vertex_interpolates_R_and_differs_from_per_pixel():
    # Interpolated and renormalized vertex R is not the per-pixel R (the lecture's
    # non-linearity): the looked-up radiance differs on some mirror pixels.
    scene = scenes.load("env_checker", 64, 64)
    pixel = render(scene, "equirect").reflected
    vertex = render(scene, "equirect", {"per": "vertex"}).reflected
    ids = pixel.max(axis=-1) > 0
    assert np.isfinite(vertex).all()
    assert (np.abs(vertex - pixel).max(axis=-1)[ids] > 1e-3).any()


def test_scene_without_environment_reflects_nothing():
    scene = scenes.load("box_on_plane", 32, 32)
    frame = render(scene, "equirect")
    assert (frame.reflected == 0).all()
    assert [p["status"] for p in frame.passes if p["name"] == "reflect"] == ["skipped"]
    np.testing.assert_array_equal(frame.color, render(scene, "forward").color)


def test_parameters_are_checked():
    tech = get("equirect")
    assert tech.resolve({}) == {"per": "pixel", "area_samples": 16}
    with pytest.raises(TechniqueError):
        tech.resolve({"per": "face"})
    with pytest.raises(TechniqueError):
        tech.resolve({"resolution": 64})


# ----------------------------------------------------------------------------- against the oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    from harness.cache import ReferenceCache

    return ReferenceCache(tmp_path_factory.mktemp("equirect") / "cache")


def oracle_of(mi, cache, scene):
    from harness.reference import ReferenceSettings, oracles

    return oracles(mi, scene, ReferenceSettings(area_samples=4), cache)


def facing_camera(scene, frame):
    """(H, W) bool: the frame's shading normal faces the camera (mirrors are one-sided)."""
    to_eye = np.asarray(scene.camera.origin) - frame.position
    return np.einsum("hwc,hwc->hw", frame.normal, to_eye) > 0


@pytest.mark.mitsuba
@pytest.mark.parametrize("name", ["env_mirrors", "env_checker"])
def test_matches_the_exact_direction_oracle(mi, cache, name):
    from harness import metrics

    scene = scenes.load(name, SIZE, SIZE)
    orc = oracle_of(mi, cache, scene)
    frame = render(scene, "equirect")
    mask = orc.reflective & (frame.object_id == orc.object_id)
    assert mask.sum() > 1000
    err = np.abs(frame.reflected - orc.env_reflection).max(axis=-1)
    front = mask & facing_camera(scene, frame)
    # Where both reflect, the lookups agree to float / normal-interpolation precision
    # (median ~1e-7, the rest are texels across a bilinear cell or a checker edge).
    assert np.median(err[front]) < 1e-5
    assert np.mean(err[front] < 1e-3) > 0.995
    assert metrics.env_rmse(frame.reflected, orc.env_reflection, front).value < 0.01
    # The only other mirror pixels are the few silhouette pixels whose interpolated
    # normal faces away (the technique treats them as one-sided and reflects nothing).
    assert (mask & ~front).sum() <= 0.002 * mask.sum()
    assert (frame.reflected[mask & ~front] == 0).all()


@pytest.mark.mitsuba
def test_per_vertex_is_worse_than_per_pixel_on_a_coarse_mirror(mi, cache, tmp_path):
    from harness import metrics

    text = pathlib.Path(scenes.load("env_mirrors").path).read_text()
    path = tmp_path / "coarse_mirrors.toml"
    path.write_text(text.replace("rings = 48", "rings = 6").replace("segments = 96", "segments = 12"))
    scene = scenes.load(path, SIZE, SIZE)
    orc = oracle_of(mi, cache, scene)
    found = {}
    for per in ("pixel", "vertex"):
        frame = render(scene, "equirect", {"per": per})
        mask = orc.reflective & (frame.object_id == orc.object_id) & (orc.object_id == 0)
        found[per] = metrics.env_rmse(frame.reflected, orc.env_reflection, mask).value
    assert found["vertex"] > 10 * found["pixel"], found
