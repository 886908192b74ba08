"""Image-based lighting against Mitsuba: a lone sphere with no lights, lit only by the
library sky (with its sun) or the checker environment, `forward` (Phong shading) vs the
path-traced reference, compared by the mean radiance over the sphere's pixels, per
channel (marker `mitsuba`)."""
from __future__ import annotations

import numpy as np
import pytest

import scenes
from harness.cache import ReferenceCache
from harness.reference import ReferenceSettings, reference
from rasterizer import render

pytestmark = pytest.mark.mitsuba

ENVIRONMENTS = {  # as in scenes/library/env_mirrors.toml and env_checker.toml
    "sky": """type = "sky"
width = 256
height = 128
sun_direction = [0.5, 0.6, 0.6]
sun_radiance = [60.0, 55.0, 45.0]
sun_angular_radius_deg = 3.0""",
    "checker": """type = "checker"
width = 512
height = 256
squares_u = 32
squares_v = 16
color_a = [1.0, 1.0, 1.0]
color_b = [0.05, 0.1, 0.3]""",
}
MATERIALS = {
    "diffuse": "albedo = [0.7, 0.7, 0.7]",
    "glossy": "albedo = [0.3, 0.3, 0.3]\nspecular = [0.5, 0.5, 0.5]\nexponent = 32",
    "no_specular": "albedo = [0.3, 0.3, 0.3]",  # the glossy one without its lobe
}


def sphere_scene(tmp_path, env: str, material: str, size: int = 64):
    path = tmp_path / f"ibl_{env}_{material}.toml"
    path.write_text(f"""name = "ibl_sphere"
purpose = "a lone sphere lit only by the environment"
[camera]
origin = [0.0, 0.5, 4.0]
target = [0.0, 0.0, 0.0]
fov_y = 35
near = 0.1
far = 100
width = {size}
height = {size}
[materials.m]
{MATERIALS[material]}
[environment]
{ENVIRONMENTS[env]}
[[objects]]
name = "ball"
shape = "sphere"
material = "m"
radius = 1.0
rings = 48
segments = 96
""")
    return scenes.load(path)


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return ReferenceCache(tmp_path_factory.mktemp("ibl_truth") / "cache")


def sphere_means(mi, cache, scene, raster_scene=None):
    """(rasterizer, reference) mean radiance (3,) over the sphere's pixels; the
    rasterizer renders raster_scene (default: the same scene)."""
    ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=2), cache)
    frame = render(raster_scene or scene, "forward", {}, "phong")
    ball = frame.object_id == 0
    assert ball.sum() > 1000
    return frame.color[ball].mean(axis=0), ref.mean[ball].mean(axis=0)


@pytest.mark.parametrize("env", ["sky", "checker"])
def test_diffuse_sphere_matches_the_reference(mi, cache, tmp_path, env):
    # Acceptance: within 5 % per channel; SH9 alone (no sun split) measured ≤ 0.2 %.
    ours, ref = sphere_means(mi, cache, sphere_scene(tmp_path, env, "diffuse"))
    assert np.all(np.abs(ours / ref - 1) <= 0.02), (ours, ref)


@pytest.mark.parametrize("env", ["sky", "checker"])
def test_glossy_sphere_matches_the_reference(mi, cache, tmp_path, env):
    # Blinn-Phong e = 32 (ks 0.5, kd 0.3): measured −1.5 % (sky), −0.1 % (checker) per
    # channel; asserted at 3 %. Without the prefiltered specular the sphere is ~45 % dark.
    scene = sphere_scene(tmp_path, env, "glossy")
    ours, ref = sphere_means(mi, cache, scene)
    assert np.all(np.abs(ours / ref - 1) <= 0.03), (ours, ref)
    diffuse_only, _ = sphere_means(mi, cache, scene, sphere_scene(tmp_path, env, "no_specular"))
    assert np.all(np.abs(diffuse_only / ref - 1) > 0.03), (diffuse_only, ref)
