"""Equirectangular mapping (Mitsuba's envmap) and procedural maps (EXR files:
tests/scenes/test_files.py)."""
import numpy as np
import pytest

from scenes import envmaps

RNG_SEED = 1234


# --- mapping ---------------------------------------------------------------------


@pytest.mark.parametrize("u,v,d", [
    (0.0, 0.0, (0, 1, 0)),      # v = 0: straight up
    (0.3, 1.0, (0, -1, 0)),     # v = 1: straight down
    (0.0, 0.5, (0, 0, -1)),     # u = 0 on the horizon: -z
    (0.25, 0.5, (1, 0, 0)),     # sin(pi/2) sin(pi/2), 0, -cos(pi/2) sin(pi/2)
    (0.5, 0.5, (0, 0, 1)),
    (0.75, 0.5, (-1, 0, 0)),
    (0.125, 0.25, (0.5, np.sqrt(0.5), -0.5)),  # phi = 45°, theta = 45°
])
def test_mitsuba_formula_at_hand_checked_uv(u, v, d):
    assert np.allclose(envmaps.uv_to_direction(u, v), d, atol=1e-12)


def test_round_trips():
    rng = np.random.default_rng(RNG_SEED)
    u, v = rng.uniform(0, 1, 1000), rng.uniform(1e-3, 1 - 1e-3, 1000)
    u2, v2 = envmaps.direction_to_uv(envmaps.uv_to_direction(u, v))
    assert np.allclose(u2, u, atol=1e-12) and np.allclose(v2, v, atol=1e-12)
    d = rng.normal(size=(50, 20, 3))
    d2 = envmaps.uv_to_direction(*envmaps.direction_to_uv(3.0 * d))
    assert d2.shape == d.shape
    assert np.allclose(d2, d / np.linalg.norm(d, axis=-1, keepdims=True), atol=1e-12)


def test_uv_ranges_and_poles_are_finite():
    d = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 0], [-1e-300, 0, -1], [1e-17, 1, 0]], dtype=float)
    u, v = envmaps.direction_to_uv(d)
    assert np.isfinite(u).all() and np.isfinite(v).all()
    assert ((u >= 0) & (u < 1)).all() and ((v >= 0) & (v <= 1)).all()
    assert v[0] == 0.0 and v[1] == 1.0


def test_texel_directions_layout():
    h, w = 8, 16
    d = envmaps.texel_directions(h, w)
    assert d.shape == (h, w, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    assert np.allclose(d[0], [0, 1, 0]) and np.allclose(d[-1], [0, -1, 0])  # v align-corners
    u, v = envmaps.direction_to_uv(d[1:-1])
    assert np.allclose(u, (np.arange(w) + 0.5) / w)  # u on texel centres
    assert np.allclose(v, (np.arange(1, h - 1) / (h - 1))[:, None])


def test_lookup_hits_texels_exactly_and_wraps():
    rng = np.random.default_rng(RNG_SEED)
    img = rng.uniform(0, 5, size=(9, 12, 3)).astype(np.float32)
    d = envmaps.texel_directions(9, 12)
    assert np.allclose(envmaps.lookup(img, d[1:-1]), img[1:-1], atol=1e-5)
    # u = 0 lies halfway between the last and the first column
    seam = envmaps.lookup(img, envmaps.uv_to_direction(0.0, 4 / 8))
    assert np.allclose(seam, (img[4, 0] + img[4, -1]) / 2, atol=1e-5)


# --- procedural maps -------------------------------------------------------------


def test_sky_gradient_and_sun():
    sun = np.array([0.3, 0.8, -0.5])
    img = envmaps.sky(128, 64, sun_direction=sun, sun_radiance=(100, 100, 100),
                      sun_angular_radius_deg=4.0, zenith=(0.1, 0.2, 0.9), horizon=(0.8, 0.8, 0.8),
                      ground=(0.2, 0.2, 0.2))
    assert img.shape == (64, 128, 3) and img.dtype == np.float32
    assert np.isfinite(img).all() and (img > 0).all()
    assert np.allclose(img[0], [0.1, 0.2, 0.9], atol=1e-6)  # zenith row
    assert np.allclose(img[-1], [0.2, 0.2, 0.2], atol=1e-6)  # nadir row
    brightest = np.unravel_index(img[..., 0].argmax(), img.shape[:2])
    d = envmaps.texel_directions(64, 128)[brightest]
    assert np.degrees(np.arccos(d @ (sun / np.linalg.norm(sun)))) < 4.0
    assert img[..., 0].max() >= 100
    assert (img[..., 0] > 50).sum() < 0.01 * img[..., 0].size  # a small disc


def test_checker_cells():
    img = envmaps.checker(64, 33, squares_u=8, squares_v=4, color_a=(1, 1, 1), color_b=(0, 0, 0))
    assert img.shape == (33, 64, 3) and img.dtype == np.float32
    assert set(np.unique(img)) == {0.0, 1.0}
    assert img[0, 0, 0] == 1.0
    row = img[10, :, 0]
    assert (np.diff(row) != 0).sum() == 7  # 8 cells across
    col = img[:, 3, 0]
    assert (np.diff(col) != 0).sum() == 3  # 4 cells down (the last row joins the last cell)


def test_lookup_in_blocks_is_the_lookup_all_at_once(monkeypatch):
    """More directions than LOOKUP_BLOCK: evaluated block by block, bit for bit the
    values (and the shape) of one lookup of them all."""
    rng = np.random.default_rng(3)
    img = rng.random((16, 32, 3), dtype=np.float32) * 10
    d = rng.normal(size=(7, 300, 3))
    monkeypatch.setattr(envmaps, "LOOKUP_BLOCK", 1 << 20)
    whole = envmaps.lookup(img, d)
    monkeypatch.setattr(envmaps, "LOOKUP_BLOCK", 256)
    blocked = envmaps.lookup(img, d)
    assert blocked.shape == whole.shape == (7, 300, 3) and blocked.dtype == np.float32
    assert np.array_equal(blocked, whole)
