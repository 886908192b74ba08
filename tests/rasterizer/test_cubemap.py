"""`cubemap`: OpenGL's cube map face table, seamless bilinear lookup, static and
rendered sources; env metrics against the exact-direction oracle and the path-traced
reference (Mitsuba tests: 64–128² images)."""
from __future__ import annotations

import numpy as np
import pytest

import scenes
from rasterizer import cubefaces, render
from rasterizer.techniques import TechniqueError, cubemap

SIZE = 128


def _unit(d):
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def gl_table(d):
    """Table 8.19 of the OpenGL 4.6 spec written out independently: (face, s, t)."""
    x, y, z = d
    a = np.abs(d)
    if a[0] >= a[1] and a[0] >= a[2]:
        face, sc, tc, ma = (0, -z, -y, x) if x > 0 else (1, z, -y, x)
    elif a[1] >= a[2]:
        face, sc, tc, ma = (2, x, z, y) if y > 0 else (3, x, -z, y)
    else:
        face, sc, tc, ma = (4, x, -y, z) if z > 0 else (5, -x, -y, z)
    return face, (sc / abs(ma) + 1) / 2, (tc / abs(ma) + 1) / 2


def seam_and_corner_directions(rng, n=200):
    """Directions on the cube's edges (two equal major components) and corners."""
    out = []
    signs = np.array([-1.0, 1.0])
    for _ in range(n):
        a, b = rng.choice(3, 2, replace=False)
        d = np.zeros(3)
        d[a], d[b] = rng.choice(signs), rng.choice(signs)
        d[3 - a - b] = rng.uniform(-1, 1)
        out.append(d * rng.uniform(0.1, 10))
    for sx in signs:
        for sy in signs:
            for sz in signs:
                out.append(np.array([sx, sy, sz]))
    out += list(np.eye(3)) + list(-np.eye(3))
    return np.array(out)


# ----------------------------------------------------------------------------- no Mitsuba


def test_lecture_example_selects_plus_z_with_s_0_6875_t_0_625_measured_upward():
    face, s, t = cubefaces.face_st(np.array([0.3, 0.2, 0.8]))
    assert cubefaces.FACE_NAMES[int(face)] == "+Z"
    assert s == pytest.approx(0.6875)
    # GL: tc = −ry, so t = (−0.2/0.8 + 1)/2 = 0.375 counted from the face's first row
    # (the top of the face image); the slide measures t upward: 1 − 0.375 = 0.625.
    assert t == pytest.approx(0.375)
    assert 1 - t == pytest.approx(0.625)


def test_face_table_matches_the_spec_and_round_trips():
    rng = np.random.default_rng(6)
    d = np.concatenate([rng.normal(size=(2000, 3)), seam_and_corner_directions(rng)])
    face, s, t = cubefaces.face_st(d)
    for k in range(len(d)):
        f, s_ref, t_ref = gl_table(d[k])
        assert face[k] == f
        assert s[k] == pytest.approx(s_ref, abs=1e-12) and t[k] == pytest.approx(t_ref, abs=1e-12)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    np.testing.assert_allclose(cubefaces.face_direction(face, s, t), _unit(d), atol=1e-12)
    # ... and back: a face's texel centres select that face at those coordinates.
    n = 8
    dirs = cubefaces.texel_directions(n)
    f2, s2, t2 = cubefaces.face_st(dirs)
    c = (np.arange(n) + 0.5) / n
    np.testing.assert_array_equal(f2, np.broadcast_to(np.arange(6)[:, None, None], (6, n, n)))
    np.testing.assert_allclose(s2, np.broadcast_to(c[None, None, :], (6, n, n)), atol=1e-12)
    np.testing.assert_allclose(t2, np.broadcast_to(c[None, :, None], (6, n, n)), atol=1e-12)


def test_zero_and_degenerate_directions_stay_finite():
    faces = np.random.default_rng(1).uniform(size=(6, 4, 4, 3)).astype(np.float32)
    d = np.array([[0, 0, 0], [1, 1, 1], [-1, 1, -1], [1, 1, 0], [0, -1, -1], [1e-300, 0, 0]], float)
    out = cubemap.lookup(faces, d)
    assert np.isfinite(out).all()
    assert (out >= faces.min() - 1e-6).all() and (out <= faces.max() + 1e-6).all()


def test_constant_environment_gives_a_constant_lookup_everywhere():
    faces = np.full((6, 5, 5, 3), 0.7, np.float32)
    d = np.concatenate([np.random.default_rng(2).normal(size=(5000, 3)),
                        seam_and_corner_directions(np.random.default_rng(3))])
    np.testing.assert_allclose(cubemap.lookup(faces, d), 0.7, rtol=1e-6)


def great_circles(rng, count=40, steps=20000):
    """(count, steps, 3) unit directions along random great circles (each crosses
    several face seams) plus circles through cube corners."""
    circles = []
    axes = [rng.normal(size=3) for _ in range(count)]
    axes += [np.array([1.0, -1.0, 0.0]), np.array([0.0, 1.0, -1.0]), np.array([1.0, 1.0, -2.0])]  # through (1,1,1)
    ang = np.linspace(0, 2 * np.pi, steps, endpoint=False)
    for n in axes:
        n = n / np.linalg.norm(n)
        a = _unit(np.cross(n, [0.3, 0.5, 0.8]))
        b = np.cross(n, a)
        circles.append(np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * b)
    return np.array(circles)


@pytest.mark.parametrize("n", [4, 16])
def test_no_cracks_across_face_seams_and_corners(n):
    """A smooth environment resampled into the cube: the lookup along great circles
    crossing every kind of seam is continuous — the biggest jump between neighbouring
    samples is no bigger than the smooth function's own change over a few steps, far
    below the jump a per-face clamp-to-edge filter makes at a seam (≈ one texel's change)."""
    env = lambda d: np.stack([1 + d[..., 0], 1 + 0.5 * d[..., 1] + 0.5 * d[..., 2] ** 2, 2 + d[..., 2]], -1)
    faces = env(cubefaces.texel_directions(n)).astype(np.float32)
    paths = great_circles(np.random.default_rng(7))
    values = cubemap.lookup(faces, paths)
    assert np.isfinite(values).all()
    jumps = np.abs(np.diff(values, axis=1)).max()
    smooth = np.abs(np.diff(env(paths), axis=1)).max()
    step = 2 * np.pi / paths.shape[1]
    texel = (np.pi / 2) / n  # angle of one texel at the face centre
    assert jumps < 6 * smooth
    assert jumps < 0.1 * texel  # a crack would jump by ~ gradient (≤ ~1.5) × texel
    # and it stays close to the smooth function (bilinear error only)
    assert np.abs(values - env(paths)).max() < 1.5 * texel
    assert step < 0.01 * texel


def test_seams_filter_the_neighbour_edge_texels():
    """Exactly on the +Z/+X seam both faces contribute half; on the (1,1,1) corner the
    three corner texels contribute equally."""
    n = 4
    faces = np.zeros((6, n, n, 3), np.float32)
    faces[4] = 1.0  # +Z
    faces[0] = 3.0  # +X
    faces[2] = 5.0  # +Y
    out = cubemap.lookup(faces, np.array([[1.0, 0.1, 1.0], [1.0, -0.3, 1.0]]))
    np.testing.assert_allclose(out, 2.0, rtol=1e-6)
    np.testing.assert_allclose(cubemap.lookup(faces, np.array([1.0, 1.0, 1.0])), 3.0, rtol=1e-6)


def test_rendered_faces_of_an_empty_surrounding_equal_the_static_map():
    """With nothing but the environment around the mirror, the six forward renders are
    the static resampling: the face cameras' orientation and flips are right."""
    scene = scenes.load("env_mirrors", 32, 32)
    solo = __import__("dataclasses").replace(scene, objects=scene.objects[:1])
    n = 16
    rendered = cubemap.rendered_faces(solo, 0, cubemap.object_center(solo.objects[0]), n, 16, "phong")
    static = cubemap.static_faces(scene.environment.image, n)
    np.testing.assert_allclose(rendered, static, rtol=1e-4, atol=1e-5)
    assert sum(cubemap.face_camera(f, (0, 0, 0), n, 0.1, 10)[1] for f in range(6)) == 6


def test_rendered_faces_show_the_neighbour_on_the_face_that_looks_at_it():
    """env_mirrors: seen from the ball's centre, the (black, albedo 0) torus at +x darkens
    the +X face and only it; the other faces show the sky as the static map does."""
    scene = scenes.load("env_mirrors", 32, 32)
    n = 16
    rendered = cubemap.rendered_faces(scene, 0, cubemap.object_center(scene.objects[0]), n, 16, "phong")
    static = cubemap.static_faces(scene.environment.image, n)
    dark = (rendered.sum(-1) < 0.2 * static.sum(-1)).reshape(6, -1).mean(axis=1)
    assert dark[0] > 0.05
    assert (dark[1:] == 0).all()
    np.testing.assert_allclose(rendered[1:], static[1:], rtol=1e-4, atol=1e-5)


def test_render_passes_and_parameters():
    scene = scenes.load("env_mirrors", 32, 32)
    frame = render(scene, "cubemap", {"resolution": 16})
    names = {p["name"]: p["status"] for p in frame.passes}
    assert names["cube_map"] == "ran" and names["env_lookup"] == "ran" and names["shadow"] == "skipped"
    assert frame.reflected.shape == (32, 32, 3) and np.isfinite(frame.color).all()
    on_mirror = frame.object_id >= 0
    assert (frame.reflected[on_mirror].sum(axis=1) > 0).mean() > 0.95
    assert (frame.reflected[~on_mirror] == 0).all()
    for bad in ({"per": "face"}, {"source": "dynamic"}, {"resolution": 0}, {"size": 3}):
        with pytest.raises(TechniqueError):
            render(scene, "cubemap", bad)
    nomirror = scenes.load("box_on_plane", 32, 32)
    frame = render(nomirror, "cubemap", {"resolution": 8})
    assert any(p["name"] == "cube_map" and p["status"] == "skipped" for p in frame.passes)


# ----------------------------------------------------------------------------- Mitsuba


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    from harness.cache import ReferenceCache

    return ReferenceCache(tmp_path_factory.mktemp("cubemap") / "cache")


def env_rmse(mi, scene, cache, params):
    from harness import metrics
    from harness.reference import ReferenceSettings, oracles

    orc = oracles(mi, scene, ReferenceSettings(area_samples=4), cache)
    frame = render(scene, "cubemap", params)
    return metrics.env_rmse(frame.reflected, orc.env_reflection, orc.reflective & (frame.object_id == orc.object_id))


@pytest.mark.mitsuba
def test_env_rmse_falls_as_resolution_grows(mi, cache):
    scene = scenes.load("env_mirrors", SIZE, SIZE)
    errors = [env_rmse(mi, scene, cache, {"resolution": n}) for n in (32, 64, 128, 256, 512)]
    assert all(e.count > 1000 for e in errors)
    values = [e.value for e in errors]
    assert all(b < a for a, b in zip(values, values[1:])), values
    assert values[-1] < 0.5 * values[0]


LOW_POLY = """
name = "cube_lowpoly"
purpose = "test"
features = ["reflective_curved", "environment"]
[camera]
origin = [0.0, 0.5, 4.0]
target = [0.0, 0.0, 0.0]
fov_y = 40
near = 0.1
far = 100
width = 128
height = 128
[materials.chrome]
albedo = [0.0, 0.0, 0.0]
mirror = [1.0, 1.0, 1.0]
[environment]
type = "checker"
width = 512
height = 256
squares_u = 16
squares_v = 8
[[objects]]
name = "ball"
shape = "icosphere"
material = "chrome"
radius = 1.0
subdivisions = 1
"""


@pytest.mark.mitsuba
def test_per_vertex_reflection_is_worse_than_per_pixel_on_a_coarse_mesh(mi, cache, tmp_path):
    path = tmp_path / "lowpoly.toml"
    path.write_text(LOW_POLY)
    scene = scenes.load(path)
    pixel = env_rmse(mi, scene, cache, {"per": "pixel"})
    vertex = env_rmse(mi, scene, cache, {"per": "vertex"})
    assert pixel.count > 2000
    assert vertex.value > 2 * pixel.value, (pixel.value, vertex.value)


NEIGHBOUR = """
name = "cube_neighbour"
purpose = "test"
[camera]
origin = [0.0, 0.3, 4.0]
target = [0.0, 0.0, 0.0]
fov_y = 40
near = 0.1
far = 100
width = 64
height = 64
[materials.chrome]
albedo = [0.0, 0.0, 0.0]
mirror = [0.9, 0.9, 0.9]
[environment]
type = "sky"
width = 256
height = 128
sun_direction = [0.5, 0.6, 0.6]
sun_radiance = [20.0, 18.0, 15.0]
[[lights]]
name = "lamp"
type = "sphere"
position = [2.5, 1.5, 3.0]
radius = 1.5
radiance = [4.0, 2.0, 1.0]
[[objects]]
name = "ball"
shape = "sphere"
material = "chrome"
radius = 1.0
rings = 48
segments = 96
"""


@pytest.mark.mitsuba
def test_rendered_cube_map_shows_the_neighbour_and_beats_static(mi, cache, tmp_path):
    from harness import metrics
    from harness.reference import ReferenceSettings, reference

    path = tmp_path / "neighbour.toml"
    path.write_text(NEIGHBOUR)
    scene = scenes.load(path)
    ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=2), cache)
    static = render(scene, "cubemap", {"source": "static", "resolution": 128})
    rendered = render(scene, "cubemap", {"source": "rendered", "resolution": 128})
    mirror = static.object_id == 0
    assert mirror.sum() > 500 and (rendered.object_id == 0).sum() == mirror.sum()
    # The lamp (orange: red ≫ blue) is in the rendered map's reflection, mostly where the
    # reference has it (the map is taken at the centre: near objects shift by parallax),
    # and not in the static one.
    orange = lambda im: (im[..., 0] > 2.0) & (im[..., 0] > 2.5 * im[..., 2]) & mirror
    lamp, lamp_ref = orange(rendered.color), orange(ref.mean)
    assert lamp.sum() > 40 and lamp_ref.sum() > 40
    assert (lamp & lamp_ref).sum() > 0.6 * lamp.sum()
    assert not orange(static.color).any()
    e_static = metrics.relmse(static.color, ref.mean, mirror).value
    e_rendered = metrics.relmse(rendered.color, ref.mean, mirror).value
    # A small lamp right next to the ball (r 0.5 at 1.7) reflects visibly displaced, and
    # relMSE punishes bright-over-dark more than missing: there static wins (see report).
    assert e_rendered < 0.5 * e_static, (e_rendered, e_static)
