"""harness.metrics: known answers for every metric in docs/metrics.md."""
from __future__ import annotations

import json
import math

import flip_evaluator
import numpy as np
import pytest

from harness import metrics as M
from harness import perceptual
from harness.perceptual import colour  # imported there with its SciPy warning silenced

pytestmark = pytest.mark.filterwarnings("error")  # no metric may warn, empty sets included


def brute_band(lit: np.ndarray, radius: float, valid: np.ndarray | None = None) -> np.ndarray:
    """The band definition, pixel by pixel: a pixel with the other value within radius."""
    h, w = lit.shape
    ok = np.ones((h, w), bool) if valid is None else valid
    ii, jj = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            near = (ii - i) ** 2 + (jj - j) ** 2 <= radius**2
            out[i, j] = ok[i, j] and bool((near & ok & (lit != lit[i, j])).any())
    return out


def half_lit(h: int = 20, w: int = 20) -> np.ndarray:
    """Reference lit on the left half (columns 0..w/2-1)."""
    lit = np.zeros((h, w), bool)
    lit[:, : w // 2] = True
    return lit


# ----------------------------------------------------------------------------- masks


def test_band_is_two_columns_each_side_of_a_vertical_boundary():
    band = M.boundary_band(half_lit(), 2.0)
    cols = np.flatnonzero(band.any(axis=0))
    assert cols.tolist() == [8, 9, 10, 11]
    assert band[:, 8:12].all() and band.sum() == 80


@pytest.mark.parametrize("radius, cols", [(0.0, []), (1.0, [9, 10]), (1.9, [9, 10]), (3.0, [7, 8, 9, 10, 11, 12])])
def test_band_width_follows_radius(radius, cols):
    band = M.boundary_band(half_lit(), radius)
    assert np.flatnonzero(band.any(axis=0)).tolist() == cols


def test_band_uses_euclidean_distance_at_a_corner():
    lit = np.zeros((9, 9), bool)
    lit[4, 4] = True  # one lit pixel: the band is the disc of radius 2 around it
    band = M.boundary_band(lit, 2.0)
    assert band.sum() == 13  # the pixel plus its 12 neighbours with dy^2 + dx^2 <= 4
    assert band[2, 4] and band[3, 3] and not band[2, 3]  # (2, 1) away: sqrt 5 > 2


def test_band_matches_brute_force_definition():
    rng = np.random.default_rng(7)
    lit = rng.random((16, 18)) < 0.5
    valid = rng.random((16, 18)) < 0.8
    for radius in (1.0, 1.5, 2.0, 2.5):
        np.testing.assert_array_equal(M.boundary_band(lit, radius), brute_band(lit, radius))
        np.testing.assert_array_equal(M.boundary_band(lit, radius, valid), brute_band(lit, radius, valid))


def test_band_ignores_changes_next_to_invalid_pixels():
    lit = half_lit()
    valid = np.ones_like(lit)
    valid[:, 10:] = False  # the shadowed side is all invalid: no change between valid pixels
    assert not M.boundary_band(lit, 2.0, valid).any()
    valid[:, 10] = True  # one valid shadowed column: band = cols 8, 9 (lit) and 10
    assert np.flatnonzero(M.boundary_band(lit, 2.0, valid).any(axis=0)).tolist() == [8, 9, 10]


def test_valid_mask_object_ids_edges_and_facing():
    ids = np.full((8, 10), -1)
    ids[:, 2:8] = 3  # object 3 in columns 2..7, background elsewhere
    valid = M.valid_mask(ids, ids, edge_px=1)
    # columns 2 and 7 touch the background: edges; 3..6 valid
    assert np.flatnonzero(valid.any(axis=0)).tolist() == [3, 4, 5, 6]
    assert valid[:, 3:7].all()
    assert np.flatnonzero(M.valid_mask(ids, ids, edge_px=0).any(axis=0)).tolist() == list(range(2, 8))
    assert np.flatnonzero(M.valid_mask(ids, ids, edge_px=2).any(axis=0)).tolist() == [4, 5]

    oracle = ids.copy()
    oracle[0, 4] = 5  # the oracle sees another object at one pixel
    v = M.valid_mask(ids, oracle, edge_px=0)
    assert not v[0, 4] and v.sum() == 8 * 6 - 1
    v = M.valid_mask(ids, oracle, edge_px=1)  # and its 4-neighbours become edges
    assert not v[0, 3] and not v[0, 5] and not v[1, 4] and v[1, 3]

    facing = np.ones((8, 10), bool)
    facing[5] = False
    v = M.valid_mask(ids, ids, facing, edge_px=1)
    assert not v[5].any() and v[4, 3:7].all()


def test_valid_mask_shape_mismatch_raises():
    with pytest.raises(ValueError, match="object id"):
        M.valid_mask(np.zeros((4, 4), int), np.zeros((4, 5), int))


# ----------------------------------------------------------------------------- hard shadows


def hard_case():
    """20×20, lit left half; band = columns 8..11. Known errors:
    3 acne pixels outside the band, 2 leak pixels outside the band,
    1 acne pixel and 1 leak pixel inside the band."""
    lit = half_lit()
    shadow = lit.astype(float)
    for i, j in [(0, 0), (5, 3), (19, 7)]:
        shadow[i, j] = 0.2  # acne
    shadow[4, 12] = 0.7  # leak
    shadow[9, 19] = 0.5  # leak: 0.5 counts as lit
    shadow[2, 9] = 0.4999  # in the band, misclassified
    shadow[3, 11] = 0.9  # in the band, misclassified
    return shadow, lit


def test_hard_shadow_known_counts():
    shadow, lit = hard_case()
    valid = np.ones_like(lit)
    band = M.boundary_band(lit, 2.0, valid)
    lit_outside = int((lit & ~band).sum())
    assert lit_outside == 20 * 8  # columns 0..7, by hand
    got = M.hard_shadow_metrics(shadow, lit, valid)
    assert got["acne_rate"].value == 3 / 160 and got["acne_rate"].count == 160
    assert got["leak_rate"].value == 2 / 160 and got["leak_rate"].count == 160
    assert got["edge_error"].value == 2 / 80 and got["edge_error"].count == 80
    assert got["acne_rate"].error_map.sum() == 3 and got["acne_rate"].error_map[5, 3] == 1
    assert got["edge_error"].error_map[2, 9] == 1 and got["edge_error"].error_map[0, 0] == 0
    for name, fn in [("acne_rate", M.acne_rate), ("leak_rate", M.leak_rate), ("edge_error", M.edge_error)]:
        single = fn(shadow, lit, valid)
        assert single.value == got[name].value and single.count == got[name].count


def test_mean_errors_see_partial_darkening_the_rates_miss():
    """A PCF-like 0.7 on lit pixels and 0.3 on shadowed ones never crosses 0.5: the
    rates say 0, the mean errors say how much."""
    lit = half_lit()
    shadow = lit.astype(float)
    shadow[:5, :8] = 0.7  # 40 of the 160 lit pixels outside the band, partly darkened
    shadow[:10, 12:] = 0.3  # 80 of the 160 shadowed pixels outside the band, partly lit
    shadow[15, 9] = 0.0  # inside the band: neither mean counts it
    got = M.hard_shadow_metrics(shadow, lit)
    assert got["acne_rate"].value == 0 and got["leak_rate"].value == 0
    assert got["acne_mae"].value == pytest.approx(40 * 0.3 / 160) and got["acne_mae"].count == 160
    assert got["leak_mae"].value == pytest.approx(80 * 0.3 / 160) and got["leak_mae"].count == 160
    assert got["acne_mae"].error_map[0, 0] == pytest.approx(0.3) and got["acne_mae"].error_map[0, 12] == 0
    assert got["leak_mae"].error_map[0, 12] == pytest.approx(0.3) and got["leak_mae"].error_map[15, 9] == 0
    for name, fn in [("acne_mae", M.acne_mae), ("leak_mae", M.leak_mae)]:
        single = fn(shadow, lit)
        assert single.value == got[name].value and single.count == got[name].count


def test_hard_shadow_respects_valid_and_band_px():
    shadow, lit = hard_case()
    valid = np.ones_like(lit)
    valid[5] = False  # drops the acne pixel (5, 3) and one pixel of each column
    got = M.hard_shadow_metrics(shadow, lit, valid)
    assert got["acne_rate"].value == 2 / (19 * 8)
    assert got["edge_error"].value == 2 / (19 * 4)
    got = M.hard_shadow_metrics(shadow, lit, None, band_px=1.0)  # band = columns 9, 10
    assert got["acne_rate"].value == 3 / (20 * 9)
    assert got["leak_rate"].value == 3 / (20 * 9)  # (3, 11) is outside this band
    assert got["edge_error"].value == 1 / 40


def test_hard_shadow_nan_is_misclassified():
    shadow, lit = hard_case()
    shadow[10, 1] = np.nan
    shadow[10, 15] = np.nan
    got = M.hard_shadow_metrics(shadow, lit)
    assert got["acne_rate"].value == 4 / 160 and got["leak_rate"].value == 3 / 160


def test_hard_shadow_empty_sets_are_nan():
    lit = np.ones((6, 6), bool)  # no boundary, no shadow
    got = M.hard_shadow_metrics(np.ones((6, 6)), lit)
    assert got["acne_rate"].value == 0.0
    assert math.isnan(got["leak_rate"].value) and got["leak_rate"].count == 0
    assert math.isnan(got["edge_error"].value) and got["edge_error"].count == 0
    none_valid = M.hard_shadow_metrics(np.ones((6, 6)), lit, np.zeros((6, 6), bool))
    assert all(math.isnan(m.value) and m.count == 0 for m in none_valid.values())
    assert not none_valid["acne_rate"].error_map.any()


# ----------------------------------------------------------------------------- soft shadows


def soft_case():
    v_row = np.array([0.0, 0.01, 0.02, 0.3, 0.5, 0.7, 0.98, 0.99, 1.0])
    err_row = np.array([0.04, 0.04, 0.04, 0.1, -0.2, 0.3, -0.05, -0.05, -0.05])
    v = np.tile(v_row, (4, 1))
    return v + np.tile(err_row, (4, 1)), v


def test_soft_shadow_known_values():
    s, v = soft_case()
    got = M.soft_shadow_metrics(s, v)
    assert got["penumbra_mae"].value == pytest.approx(0.2, abs=1e-12)
    assert got["penumbra_rmse"].value == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09) / 3), abs=1e-12)
    assert got["umbra_error"].value == pytest.approx(0.04, abs=1e-12)  # V = 0.02 is umbra
    assert got["lit_error"].value == pytest.approx(0.05, abs=1e-12)  # V = 0.98 is lit
    assert [got[n].count for n in M.SOFT_SHADOW_NAMES] == [12, 12, 12, 12]
    assert got["penumbra_mae"].error_map[0, 4] == pytest.approx(0.2) and got["penumbra_mae"].error_map[0, 0] == 0
    assert got["penumbra_rmse"].error_map[0, 5] == pytest.approx(0.09)


def test_soft_shadow_valid_and_empty():
    s, v = soft_case()
    valid = np.ones(v.shape, bool)
    valid[:, 4] = False
    assert M.penumbra_mae(s, v, valid).value == pytest.approx(0.2)  # (0.1 + 0.3) / 2
    assert M.penumbra_mae(s, v, valid).count == 8
    flat = np.ones((3, 3))
    assert math.isnan(M.penumbra_mae(flat, flat).value) and M.penumbra_rmse(flat, flat).count == 0
    assert math.isnan(M.umbra_error(flat, flat).value) and M.lit_error(flat, flat).value == 0.0


# ----------------------------------------------------------------------------- environment maps


def env_case():
    """Reflective pixels: a 4×4 block; test 0.6 vs reference 0.5 there, garbage elsewhere."""
    ref = np.full((8, 8, 3), 0.5)
    test = np.full((8, 8, 3), 0.6)
    mask = np.zeros((8, 8), bool)
    mask[2:6, 2:6] = True
    test[~mask] = 7.0
    return test, ref, mask


def test_env_rmse_and_relmse_closed_form():
    test, ref, mask = env_case()
    assert M.env_rmse(test, ref, mask).value == pytest.approx(0.1, abs=1e-12)
    assert M.env_relmse(test, ref, mask).value == pytest.approx(0.01 / (0.25 + 1e-2), abs=1e-12)
    assert M.env_rmse(test, ref, mask).count == 16
    assert M.env_rmse(test, ref, mask).error_map[0, 0] == 0
    # channels count separately: error 0.3 in one channel only → RMSE 0.3 / sqrt(3)
    t2 = ref.copy()
    t2[..., 1] += 0.3
    assert M.env_rmse(t2, ref, mask).value == pytest.approx(0.3 / math.sqrt(3), abs=1e-12)


def lab_grey(y: float) -> np.ndarray:
    """CIELab of a neutral grey of luminance y (CIE formula, y > 0.008856)."""
    return np.array([116.0 * y ** (1 / 3) - 16.0, 0.0, 0.0])


def test_lab_from_linear_scaling_and_white_point():
    lab = perceptual.lab_from_linear(np.array([[1.0, 1.0, 1.0], [0.18, 0.18, 0.18], [-1.0, -2.0, -3.0]]))
    np.testing.assert_allclose(lab[0], [100.0, 0.0, 0.0], atol=1e-9)  # D65 white, Y = 1 → L* = 100
    np.testing.assert_allclose(lab[1], lab_grey(0.18), atol=1e-9)  # L* = 49.496
    np.testing.assert_allclose(lab[2], [0.0, 0.0, 0.0], atol=1e-9)  # negatives clipped


def test_de2000_identical_is_zero():
    rng = np.random.default_rng(1)
    img = rng.random((6, 7, 3)) * 2.0
    got = M.env_metrics(img, img.copy(), np.ones((6, 7), bool))
    assert got["env_de2000_mean"].value == 0.0 and got["env_de2000_p95"].value == 0.0
    assert got["env_rmse"].value == 0.0 and got["env_flip"].value == 0.0


def test_de2000_grey_pair_against_colour_science():
    test = np.full((2, 2, 3), 0.18)
    ref = np.full((2, 2, 3), 0.2)
    expected = float(colour.difference.delta_E_CIE2000(lab_grey(0.18), lab_grey(0.2)))
    # neutral greys: ΔE00 = ΔL / S_L with S_L = 1 + 0.015 (L̄ - 50)^2 / sqrt(20 + (L̄ - 50)^2)
    l1, l2 = lab_grey(0.18)[0], lab_grey(0.2)[0]
    lbar = (l1 + l2) / 2
    by_hand = abs(l2 - l1) / (1 + 0.015 * (lbar - 50) ** 2 / math.sqrt(20 + (lbar - 50) ** 2))
    assert expected == pytest.approx(by_hand, rel=1e-9)
    assert expected == pytest.approx(2.3377, abs=1e-4)
    got = M.env_de2000_mean(test, ref, np.ones((2, 2), bool))
    assert got.value == pytest.approx(expected, rel=1e-9)
    assert M.env_de2000_p95(test, ref).value == pytest.approx(expected, rel=1e-9)


def test_de2000_mean_and_p95_of_coloured_pixels():
    rng = np.random.default_rng(2)
    ref = rng.random((5, 8, 3))
    test = ref * rng.uniform(0.7, 1.3, (5, 8, 3))
    mask = rng.random((5, 8)) < 0.7
    per_pixel = colour.difference.delta_E_CIE2000(perceptual.lab_from_linear(test[mask]), perceptual.lab_from_linear(ref[mask]))
    got = M.env_metrics(test, ref, mask)
    assert got["env_de2000_mean"].value == pytest.approx(per_pixel.mean(), rel=1e-9)
    assert got["env_de2000_p95"].value == pytest.approx(np.percentile(per_pixel, 95), rel=1e-9)
    assert got["env_de2000_p95"].count == mask.sum()
    np.testing.assert_allclose(got["env_de2000_mean"].error_map[mask], per_pixel, rtol=1e-6)
    assert not got["env_de2000_mean"].error_map[~mask].any()
    assert set(got) == set(M.ENV_NAMES)


def test_env_empty_mask_is_nan():
    test, ref, _ = env_case()
    got = M.env_metrics(test, ref, np.zeros((8, 8), bool))
    assert all(math.isnan(m.value) and m.count == 0 for m in got.values())


# ----------------------------------------------------------------------------- FLIP


def flip_pair():
    rng = np.random.default_rng(3)
    ref = rng.random((24, 24, 3)).astype(np.float32)
    test = ref.copy()
    test[8:16, 8:16] *= 1.8
    return test, ref


def test_flip_identical_zero_and_different_positive():
    test, ref = flip_pair()
    assert M.flip(ref, ref.copy()).value == 0.0
    got = M.flip(test, ref)
    _, fe_mean, _ = flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False)
    assert got.value > 0 and got.value == pytest.approx(fe_mean, rel=1e-5)
    assert got.error_map.shape == (24, 24) and got.error_map.dtype == np.float32
    assert got.error_map[12, 12] > got.error_map[0, 0]


def test_env_flip_averages_the_full_image_map_over_mask():
    test, ref = flip_pair()
    mask = np.zeros((24, 24), bool)
    mask[6:18, 6:18] = True
    full = perceptual.flip_map(test, ref)
    got = M.env_flip(test, ref, mask)
    assert got.value == pytest.approx(float(full[mask].astype(np.float64).mean()), rel=1e-9)
    assert got.count == 144 and got.error_map[0, 0] == 0


def test_flip_degenerate_and_bad_inputs():
    black = np.zeros((8, 8, 3), np.float32)
    assert M.flip(black, black).value == 0.0  # flip-evaluator alone would exit the process
    bright = np.full((8, 8, 3), 0.5, np.float32)
    assert M.flip(bright, black).value > 0.5
    assert M.flip(np.full((4, 4), 0.3), np.full((4, 4), 0.3)).value == 0.0  # grey (H, W)
    assert M.flip(-bright, black).value == 0.0  # negatives clipped
    with pytest.raises(ValueError, match="finite"):
        M.flip(np.full((4, 4, 3), np.nan), bright[:4, :4])
    with pytest.raises(ValueError, match="shape"):
        M.flip(bright, bright[:4])
    with pytest.raises(ValueError, match="mode"):
        M.flip(bright, bright, mode="hdr10")


def test_flip_ldr_mode():
    test, ref = flip_pair()
    got = M.flip(np.clip(test, 0, 1), ref, mode="LDR")
    _, fe_mean, _ = flip_evaluator.evaluate(ref, np.clip(test, 0, 1), "LDR", applyMagma=False)
    assert got.value == pytest.approx(fe_mean, rel=1e-5) and got.value > 0


# ----------------------------------------------------------------------------- whole image


def test_relmse_closed_form_and_eps():
    ref = np.full((4, 5, 3), 0.5)
    test = np.full((4, 5, 3), 0.6)
    assert M.relmse(test, ref).value == pytest.approx(0.01 / 0.26, abs=1e-12)
    assert M.relmse(test, ref, eps=0.0).value == pytest.approx(0.04, abs=1e-12)
    assert M.relmse(test, ref).count == 20
    assert math.isnan(M.relmse(test, ref, np.zeros((4, 5), bool)).value)


def test_relmse_regions_equal_relmse_over_each_mask():
    rng = np.random.default_rng(7)
    ref, test = rng.random((6, 7, 3)), rng.random((6, 7, 3))
    masks = {"a": rng.random((6, 7)) < 0.5, "b": np.ones((6, 7), bool), "none": np.zeros((6, 7), bool)}
    got = M.relmse_regions(test, ref, masks)
    assert list(got) == list(masks)
    for name, mask in masks.items():
        one = M.relmse(test, ref, mask)
        assert got[name].count == one.count and np.array_equal(got[name].error_map, one.error_map)
        assert got[name].value == one.value or (math.isnan(one.value) and math.isnan(got[name].value))
    with pytest.raises(ValueError, match="a has shape"):
        M.relmse_regions(test, ref, {"a": masks["a"][:, :3]})


def test_psnr_known_mse():
    ref = np.ones((4, 4, 3))
    assert M.psnr(np.full((4, 4, 3), 0.9), ref).value == pytest.approx(20.0, abs=1e-9)  # MSE 0.01
    assert M.psnr(np.full((4, 4, 3), 0.9), ref, peak=2.0).value == pytest.approx(10 * math.log10(400), abs=1e-9)
    assert M.psnr(ref.copy(), ref).value == math.inf
    assert M.psnr(np.full((4, 4, 3), 1.5), ref).value == math.inf  # clipped to the peak
    assert math.isnan(M.psnr(ref, np.zeros((4, 4, 3))).value)  # peak 0
    assert math.isnan(M.psnr(ref, ref, np.zeros((4, 4), bool)).value)


# ----------------------------------------------------------------------------- noise


def test_noise_floor_closed_form():
    mean = np.full((3, 4, 3), 0.5)
    var = np.full((3, 4, 3), 0.0026)
    assert M.noise_floor(mean, var) == pytest.approx(0.01, abs=1e-12)
    assert M.noise_floor(mean, var, eps=0.0) == pytest.approx(0.0104, abs=1e-12)
    assert math.isnan(M.noise_floor(mean, var, np.zeros((3, 4), bool)))
    with pytest.raises(ValueError):
        M.noise_floor(mean, var[:2])


def test_noise_floor_predicts_relmse_of_a_noisy_estimate():
    rng = np.random.default_rng(4)
    truth = rng.uniform(0.2, 1.0, (48, 48, 3))
    k = 16
    seeds = truth + rng.normal(0.0, 0.1, (k, 48, 48, 3))
    mean = seeds.mean(axis=0)
    var_of_mean = seeds.var(axis=0, ddof=1) / k
    floor = M.noise_floor(mean, var_of_mean)
    assert M.relmse(mean, truth).value == pytest.approx(floor, rel=0.1)


def test_within_noise_and_flags():
    assert M.within_noise(0.02, 0.01) and not M.within_noise(0.021, 0.01)
    assert M.within_noise(0.03, 0.01, factor=3.0)
    assert not M.within_noise(math.nan, 0.01) and not M.within_noise(None, 0.01)
    got = M.with_noise_flags({"relmse": 0.01, "flip": 0.2, "psnr": 30.0}, {"relmse": 0.006, "flip": 0.05})
    assert got == {"relmse": 0.01, "flip": 0.2, "psnr": 30.0, "within_noise": {"relmse": True, "flip": False}}


def test_summarize_is_json_safe():
    shadow, lit = hard_case()
    recs = M.hard_shadow_metrics(shadow, lit)
    recs["psnr"] = M.psnr(np.ones((2, 2)), np.ones((2, 2)))
    recs["leak_rate"] = M.leak_rate(np.ones((3, 3)), np.ones((3, 3), bool))
    out = M.summarize(recs)
    assert out == {"acne_rate": 3 / 160, "edge_error": 2 / 80, "psnr": None, "leak_rate": None,
                   "acne_mae": pytest.approx(3 * 0.8 / 160), "leak_mae": pytest.approx((0.7 + 0.5) / 160)}
    json.dumps(out, allow_nan=False)


def test_metric_maps_are_float32_and_zero_outside():
    shadow, lit = hard_case()
    valid = np.ones_like(lit)
    valid[0] = False
    for m in M.hard_shadow_metrics(shadow, lit, valid).values():
        assert m.error_map.dtype == np.float32 and m.error_map.shape == (20, 20)
        assert isinstance(m.count, int) and not m.error_map[0].any()
