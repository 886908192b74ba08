"""The reference's transport (harness.transport): pixel-centre paths, mirror chains
ending in direct light — against Mitsuba's own `path` integrator where they must agree,
and against it where they must not (diffuse interreflection). Marker `mitsuba`."""
from __future__ import annotations

import numpy as np
import pytest

from harness import metrics, regions, transport
from harness.cache import ReferenceCache
from harness.mitsuba_scene import to_mitsuba
from harness.reference import ReferenceSettings, mirror_reference_recursion, oracles, reference
from rasterizer import render
from rasterizer.geometry import camera_rays
from scenes import load

pytestmark = pytest.mark.mitsuba


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    mi = activate(choose_variant())
    if mi.variant().startswith("scalar"):
        pytest.skip("scalar variants fall back to Mitsuba's film and path integrator (harness.reference)")
    return mi


def path_estimator(mi, mi_scene, sampler, ray, max_depth):
    """Mitsuba's own integrator of the scene (`path`) through the same rays."""
    value, _, _ = mi_scene.integrator().sample(mi_scene, sampler, ray)
    return value


def centre(mi, scene, tmp_path, depth, spp=64, seed=0, estimator=None):
    """(H, W, 3) pixel-centre render of `scene` with the path depth `depth`."""
    mi_scene = to_mitsuba(mi, scene, tmp_path, max_depth=depth)
    cam = scene.camera
    rgb = transport.centre_render(mi, mi_scene, camera_rays(cam).reshape(-1, 3), cam.origin, spp, seed, depth,
                                  estimator)
    return rgb.reshape(cam.height, cam.width, 3)


def test_direct_light_equals_mitsubas_path_at_depth_2(mi, tmp_path):
    """Point light, no mirrors: both are deterministic at pixel centres and equal;
    a rect area light: equal within noise."""
    scene = load("box_on_plane", width=40, height=40)
    ours = centre(mi, scene, tmp_path, 2, spp=4)
    theirs = centre(mi, scene, tmp_path, 2, spp=4, estimator=path_estimator)
    assert ours.max() > 0.1
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-7)
    soft = load("area_light", width=40, height=40)
    a = np.stack([centre(mi, soft, tmp_path, 2, 64, seed=s) for s in range(4)])
    b = np.stack([centre(mi, soft, tmp_path, 2, 64, seed=10 + s, estimator=path_estimator) for s in range(4)])
    se = np.sqrt((a.var(axis=0, ddof=1) + b.var(axis=0, ddof=1)) / 4).mean()  # standard error of the difference
    assert abs(a.mean() - b.mean()) < 4 * se / np.sqrt(a[0].size) + 1e-6, (a.mean(), b.mean(), se)


def test_no_diffuse_interreflection(mi, tmp_path):
    """two_mirrors: the ball's side away from the light is 0 in the reference whatever
    the depth (no technique draws bounce light); Mitsuba's path at depth 3 lights it by
    the floor's bounce light, which the old references counted against every technique."""
    scene = load("two_mirrors", width=96, height=96)
    orc = oracles(mi, scene, ReferenceSettings(spp=4, seeds=2, area_samples=1), ReferenceCache(tmp_path / "c"))
    ball = [o.name for o in scene.objects].index("ball")
    dark = (orc.object_id == ball) & ~orc.facing[0]
    assert dark.sum() > 10
    direct = centre(mi, scene, tmp_path, 2, spp=4)
    deeper = centre(mi, scene, tmp_path, 5, spp=4)
    assert np.all(direct[dark] == 0) and np.all(deeper[dark] == 0)
    path = centre(mi, scene, tmp_path, 3, spp=64, estimator=path_estimator)
    assert path[dark].mean() > 1e-2


def test_a_mirror_chain_ends_in_the_rasterizers_direct_light(mi, tmp_path):
    """two_mirrors: over the mirror pixels whose recursion the technique draws and whose
    chain ends at a lit point, the mirror technique at full depth matches the
    reference (the remaining error is the shadows it does not draw)."""
    scene = load("two_mirrors", width=64, height=64)
    cache = ReferenceCache(tmp_path / "c")
    settings = ReferenceSettings(spp=8, seeds=2, area_samples=1)
    ref = reference(mi, scene, settings, cache)
    assert ref.meta["integrator"]["max_depth"] == mirror_reference_recursion() + 2
    assert ref.meta["noise_floor"] == 0  # point light, mirrors: no randomness at pixel centres
    orc = oracles(mi, scene, settings, cache)
    on_mirror = regions.planar_mirror_pixels(scene, orc.object_id)
    shallow = metrics.relmse(render(scene, "mirror", {"depth": 1}).color, ref.mean, on_mirror).value
    deep = metrics.relmse(render(scene, "mirror", {"depth": 8}).color, ref.mean, on_mirror).value
    # lit, fully drawn: the brightest half of the mirror pixels in the depth-8 image
    img = render(scene, "mirror", {"depth": 8}).color
    lum = img.mean(axis=2)
    lit = on_mirror & (lum > np.median(lum[on_mirror])) & (ref.mean.mean(axis=2) > 0.02)
    assert lit.sum() > 200
    rel = metrics.relmse(img, ref.mean, lit & metrics.valid_mask(orc.object_id, orc.object_id, edge_px=1)).value
    assert rel < 0.05, (rel, shallow, deep)
