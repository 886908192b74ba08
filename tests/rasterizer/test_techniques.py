"""Every registered technique on every library scene: finite output, timings, and a
reason for whatever it skipped."""
from __future__ import annotations

import numpy as np
import pytest

from rasterizer import registry, render
from scenes import library, load

SIZE = 40


@pytest.fixture(scope="module")
def scenes():
    return {name: load(path, width=SIZE, height=SIZE) for name, path in library()}


@pytest.mark.parametrize("technique", sorted(registry()))
def test_runs_on_every_library_scene_without_nan(technique, scenes):
    for name, scene in scenes.items():
        frame = render(scene, technique)
        assert frame.color.shape == (SIZE, SIZE, 3), name
        assert np.isfinite(frame.color).all(), (technique, name)
        assert frame.shadow.shape == (len(scene.lights), SIZE, SIZE), name
        assert np.isfinite(frame.shadow).all() and np.all((frame.shadow >= 0) & (frame.shadow <= 1)), name
        assert frame.time_s["total"] > 0 and set(frame.time_s) >= {"raster", "total"}, name
        for p in frame.passes:
            assert p["status"] in ("ran", "reused", "skipped"), (name, p)
            if p["status"] != "ran":
                assert p["reason"], (technique, name, p)


def test_every_technique_rejects_unknown_parameters():
    from rasterizer import TechniqueError

    scene = load("box_on_plane", width=16, height=16)
    for technique in registry():
        with pytest.raises(TechniqueError, match="unknown parameter 'no_such_param'"):
            render(scene, technique, {"no_such_param": 1})


@pytest.mark.parametrize("technique", sorted(registry()))
def test_a_scene_with_nothing_but_the_sky_renders(technique):
    import dataclasses

    scene = load("env_mirrors", width=16, height=16)
    empty = dataclasses.replace(scene, objects=())
    frame = render(empty, technique)
    assert np.isfinite(frame.color).all() and (frame.object_id == -1).all()
    np.testing.assert_array_equal(frame.color, render(empty, "forward").color)  # the sky itself


def test_a_record_lists_only_the_parameters_the_technique_uses():
    """multi_light's inner-technique parameters apply to one inner technique each
    (Param.when): `used` keeps the chosen inner's and drops the other's, which resolve
    checks are at their defaults; techniques without conditions keep everything."""
    from rasterizer.techniques import get
    from rasterizer.techniques.multi_light import MAP_KEYS, VOLUME_KEYS

    ml = get("multi_light")
    volume = ml.used(ml.resolve({"samples": 4}))
    assert set(MAP_KEYS) & set(volume) == set() and "resolution" not in volume
    assert set(VOLUME_KEYS) <= set(volume) and volume["samples"] == 4
    maps = ml.used(ml.resolve({"inner": "shadow_map", "bias": 0.01}))
    assert set(VOLUME_KEYS) & set(maps) == set() and maps["bias"] == 0.01 and "resolution" in maps
    sm = get("shadow_map")
    assert sm.used(sm.resolve({})) == sm.resolve({})
