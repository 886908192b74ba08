"""penumbra's HDR-FLIP exposure range (harness/perceptual.py; docs/metrics.md, "FLIP's
exposure range"): HDR-FLIP's own formula over the reference's valid pixels, passed to
flip-evaluator explicitly.

The expected numbers are derived here by hand, not with the module's helpers. For the
ACES tone curve T(x) = (a x² + b x) / (d x² + e x + f) with FLIP's constants
(a = 0.36·2.51, b = 0.6·0.03, d = 0.36·2.43, e = 0.6·0.59, f = 0.14), the input x* that
T maps to 0.85 is the larger root of (a − 0.85 d) x² + (b − 0.85 e) x − 0.85 f = 0.
"""
from __future__ import annotations

import math

import flip_evaluator
import numpy as np
import pytest

from harness import perceptual

A, B, D, E, F = 0.36 * 2.51, 0.6 * 0.03, 0.36 * 2.43, 0.6 * 0.59, 0.14
QA, QB, QC = A - 0.85 * D, B - 0.85 * E, -0.85 * F
X_STAR = (-QB + math.sqrt(QB * QB - 4 * QA * QC)) / (2 * QA)  # ≈ 2.1189

SIZE = 64
OBJECT = (slice(16, 48), slice(8, 40))  # a 32 × 32 object on a black background
OBJECT_PIXELS = 32 * 32  # a quarter of the image: the whole image's median is 0


def scene_pair(seed: int = 7):
    """(test, reference, valid): a 64² HDR reference with a black background and an
    object of constant luminance 2 (grey RGB 2), a noisy test image of it, and the mask
    of the object's pixels."""
    rng = np.random.default_rng(seed)
    ref = np.zeros((SIZE, SIZE, 3), np.float32)
    ref[OBJECT] = 2.0
    valid = np.zeros((SIZE, SIZE), bool)
    valid[OBJECT] = True
    test = ref * rng.uniform(0.7, 1.3, ref.shape).astype(np.float32)
    return test, ref, valid


def test_the_hand_derived_tone_target():
    """Sanity of the derivation the other tests use: T(x*) = 0.85."""
    x = X_STAR
    assert (A * x * x + B * x) / (D * x * x + E * x + F) == pytest.approx(0.85, rel=1e-12)
    assert X_STAR == pytest.approx(2.1189, abs=1e-4)


def test_range_comes_from_the_valid_pixels():
    """Object of constant luminance Y = 2: median = max = 2, so start = stop =
    log2(x*/2) and FLIP's minimum of 2 exposures. Over all pixels the median would be 0
    (three quarters are background) and the stop exposure ~log2(x*/2⁻²³)."""
    _, ref, valid = scene_pair()
    got = perceptual.hdr_exposure_range(ref, valid)
    expected = math.log2(X_STAR / 2.0)  # ≈ 0.0833
    assert got.start == pytest.approx(expected, abs=1e-5)
    assert got.stop == pytest.approx(expected, abs=1e-5)
    assert got.count == 2
    assert got.source == "valid"


def test_range_uses_median_and_max_of_the_valid_pixels():
    """An object whose valid pixels are 3/4 at Y = 0.8 and 1/4 at Y = 8: median 0.8,
    max 8 → start = log2(x*/8), stop = log2(x*/0.8), count = ceil(log2(10) = 3.32) = 4.
    A brighter pixel outside the mask (an emitter) and the black background change
    nothing."""
    _, ref, valid = scene_pair()
    ref[OBJECT] = 0.8
    ref[16:24, 8:40] = 8.0  # 8 of the object's 32 rows
    ref[0, 0] = 100.0  # not valid: must not set the start exposure
    got = perceptual.hdr_exposure_range(ref, valid)
    assert got.start == pytest.approx(math.log2(X_STAR / 8.0), abs=1e-5)
    assert got.stop == pytest.approx(math.log2(X_STAR / 0.8), abs=1e-5)
    assert got.count == 4


def test_black_valid_pixels_do_not_pull_the_median_down():
    """More than half of the valid pixels black (a shadow lit by no other light): the
    median is of the lit quarter, which FLIP's formula over all of them would have
    taken as 0 (raised to 2⁻²³: 24 exposures)."""
    _, ref, valid = scene_pair()
    ref[OBJECT] = 0.5
    ref[16:24, 8:40] = 2.0   # the lit quarter: half at Y = 2 ...
    ref[20:24, 8:40] = 1.0   # ... and half at Y = 1 → upper-middle value 2
    ref[24:48, 8:40] = 0.0   # 3/4 of the object in shadow
    got = perceptual.hdr_exposure_range(ref, valid)
    assert got.source == "valid"
    assert got.start == pytest.approx(math.log2(X_STAR / 2.0), abs=1e-5)
    assert got.stop == pytest.approx(math.log2(X_STAR / 2.0), abs=1e-5)
    assert got.count == 2
    flips_own = perceptual.exposure_range_of(ref[..., 0][valid])  # grey: Y = R
    assert flips_own.count == 24


def test_a_black_median_is_raised_to_float32_epsilon_as_flip_does():
    """FLIP's formula itself: more than half of the luminances 0 → median raised to
    FLIP's 2⁻²³, so stop = log2(x*/2⁻²³) (finite: an infinite stop would make
    flip-evaluator choose its own range)."""
    y = np.zeros(64, np.float32)
    y[:16] = 2.0
    got = perceptual.exposure_range_of(y)
    assert got.start == pytest.approx(math.log2(X_STAR / 2.0), abs=1e-5)
    assert got.stop == pytest.approx(math.log2(X_STAR) + 23.0, abs=1e-5)
    assert got.count == 24


def test_the_median_is_the_upper_middle_value_as_flip_takes_it():
    """Even count: of the valid luminances sorted, the n/2-th (0-based), as
    flip-evaluator's nth_element: half the object at Y = 1, half at Y = 4 → median 4."""
    _, ref, valid = scene_pair()
    ref[OBJECT] = 1.0
    ref[32:48, 8:40] = 4.0  # exactly half of the object
    got = perceptual.hdr_exposure_range(ref, valid)
    assert got.stop == pytest.approx(math.log2(X_STAR / 4.0), abs=1e-5)


def test_fewer_exposures_than_flips_automatic_range():
    """flip-evaluator's automatic range on the black-background reference (median of all
    pixels = 0, raised to float32 eps) spans ~24 exposures; ours 2. And with no mask, ours
    is exactly FLIP's automatic range."""
    test, ref, valid = scene_pair()
    _, _, auto = flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False, computeMeanError=False)
    assert auto["stopExposure"] == pytest.approx(math.log2(X_STAR / 2.0**-23), abs=1e-4)
    assert auto["numExposures"] == 24
    ours = perceptual.hdr_exposure_range(ref, valid)
    assert ours.count == 2 < auto["numExposures"]
    whole = perceptual.hdr_exposure_range(ref)
    assert (whole.start, whole.stop, whole.count) == (auto["startExposure"], auto["stopExposure"], auto["numExposures"])
    assert whole.source == "reference"


def test_the_range_is_passed_to_flip(monkeypatch):
    """flip_evaluate hands flip-evaluator exactly the range it reports: object 1/4 at
    Y = 2, 3/4 at Y = 0.3 → start log2(x*/2), stop log2(x*/0.3), count ceil(2.74) = 3."""
    test, ref, valid = scene_pair()
    ref[24:48, 8:40] = 0.3
    seen = []
    real = flip_evaluator.evaluate

    def spy(reference, test, mode, **kwargs):
        seen.append(dict(kwargs["parameters"]))
        return real(reference, test, mode, **kwargs)

    monkeypatch.setattr(flip_evaluator, "evaluate", spy)
    fmap, used = perceptual.flip_evaluate(test, ref, "HDR", valid)
    assert seen == [{"startExposure": used.start, "stopExposure": used.stop, "numExposures": used.count}]
    assert used.start == pytest.approx(math.log2(X_STAR / 2.0), abs=1e-5)
    assert used.stop == pytest.approx(math.log2(X_STAR / 0.3), abs=1e-5)
    assert used.count == 3
    assert fmap.shape == (SIZE, SIZE) and fmap.dtype == np.float32


def test_the_same_range_for_every_test_image_against_one_reference():
    """The range depends on the reference (and mask) alone: wildly different test
    images — noisy, with fireflies on the background, black — all get the reference's."""
    _, ref, valid = scene_pair()
    ref[32:48, 8:40] = 0.7  # half the object: the median is the upper middle, 2
    expected = (math.log2(X_STAR / 2.0), math.log2(X_STAR / 2.0), 2)
    tests = [np.zeros_like(ref)]
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        test = ref * rng.uniform(0.0, 3.0, ref.shape).astype(np.float32)
        test[rng.random((SIZE, SIZE)) < 0.1] = 50.0
        tests.append(test)
    for test in tests:
        _, used = perceptual.flip_evaluate(test, ref, "HDR", valid)
        assert (used.start, used.stop, used.count) == (
            pytest.approx(expected[0], abs=1e-5), pytest.approx(expected[1], abs=1e-5), expected[2])


def test_identical_images_have_zero_error():
    test, ref, valid = scene_pair()
    fmap, used = perceptual.flip_evaluate(test, test.copy(), "HDR", valid)
    assert used.count >= 2 and float(np.abs(fmap).max()) == 0.0
    assert float(perceptual.flip_map(ref, ref.copy(), "HDR", valid).max()) == 0.0


def test_different_images_have_error_on_the_object():
    test, ref, valid = scene_pair()
    fmap = perceptual.flip_map(test, ref, "HDR", valid)
    assert fmap[valid].mean() > 0.01


def test_black_valid_pixels_fall_back_to_the_whole_reference_then_the_test():
    """A reference black on its valid pixels but not elsewhere: its whole-image range;
    black everywhere: the test image's; both black: no range and a zero map."""
    test, ref, valid = scene_pair()
    ref[OBJECT] = 0.0
    ref[0:8, 0:8] = 4.0  # outside the mask
    got = perceptual.hdr_exposure_range(ref, valid, test=test)
    assert got.source == "reference" and got.start == pytest.approx(math.log2(X_STAR / 4.0), abs=1e-5)
    black = np.zeros_like(ref)
    got = perceptual.hdr_exposure_range(black, valid, test=test)
    assert got.source == "test"
    peak = float((test.astype(np.float64) @ [0.2126, 0.7152, 0.0722]).max())
    assert got.start == pytest.approx(math.log2(X_STAR / peak), abs=1e-5)
    fmap, used = perceptual.flip_evaluate(black, black, "HDR", valid)
    assert used is None and fmap.shape == (SIZE, SIZE) and not fmap.any()


def test_valid_mask_shape_is_checked():
    test, ref, valid = scene_pair()
    with pytest.raises(ValueError, match="valid"):
        perceptual.flip_map(test, ref, "HDR", valid[:8])


def test_ldr_mode_ignores_the_mask():
    test, ref, valid = scene_pair()
    t, r = np.clip(test / 4, 0, 1), np.clip(ref / 4, 0, 1)
    fmap, used = perceptual.flip_evaluate(t, r, "LDR", valid)
    assert used is None
    assert np.array_equal(fmap, perceptual.flip_map(t, r, "LDR"))


# FLIP evaluated on the images' content window (perceptual.content_window) ------------

def whole_map(test, ref, mode="HDR", params=None):
    """flip-evaluator's map of the whole images, as flip_evaluate would pass them."""
    params = params if params is not None else {"startExposure": -2.0, "stopExposure": 2.0, "numExposures": 4}
    emap, _, _ = flip_evaluator.evaluate(np.ascontiguousarray(ref, np.float32), np.ascontiguousarray(test, np.float32),
                                         mode, applyMagma=False, computeMeanError=False, parameters=params)
    return np.asarray(emap, np.float32).reshape(test.shape[:2])


def boxed_pair(rows, cols, size=96, seed=3):
    """A textured HDR object in rows × cols of a black size² image, and a noisy test image."""
    rng = np.random.default_rng(seed)
    ref = np.zeros((size, size, 3), np.float32)
    ref[rows, cols] = rng.uniform(0.0, 3.0, ref[rows, cols].shape)
    test = np.clip(ref * rng.normal(1.0, 0.3, ref.shape), 0.0, None).astype(np.float32)
    return test, ref


def test_flips_reach_follows_its_filters_at_67_ppd():
    """⌈3·√(0.04 / 2π²)·67.02⌉ = ⌈9.05⌉ = 10 (the colour filter), ⌈3·0.041·67.02⌉ = 9."""
    assert perceptual.flip_reach_px() == 10
    assert perceptual.flip_reach_px(30.0) == 5  # ⌈4.05⌉ and ⌈3.69⌉


@pytest.mark.parametrize("rows, cols", [
    (slice(30, 60), slice(40, 70)),  # inside: a window on every side
    (slice(0, 25), slice(50, 96)),  # touching the top and right edges
    (slice(80, 96), slice(0, 96)),  # a band along the bottom
])
def test_the_windowed_map_is_the_whole_map_bit_for_bit(rows, cols):
    test, ref = boxed_pair(rows, cols)
    params = {"startExposure": -2.0, "stopExposure": 2.0, "numExposures": 4}
    assert perceptual.content_window(test, ref, perceptual.flip_reach_px()) is not None  # it does crop
    got = perceptual._evaluate_window(test, ref, "HDR", params)
    np.testing.assert_array_equal(got, whole_map(test, ref, params=params))


def test_a_window_one_pixel_short_of_flips_reach_changes_the_map(monkeypatch):
    """The reach is what makes the window exact: one pixel less and the errors that
    spread past the object are cut off."""
    test, ref = boxed_pair(slice(30, 60), slice(40, 70))
    params = {"startExposure": -2.0, "stopExposure": 2.0, "numExposures": 4}
    monkeypatch.setattr(perceptual, "flip_reach_px", lambda: 9)
    assert not np.array_equal(perceptual._evaluate_window(test, ref, "HDR", params),
                              whole_map(test, ref, params=params))


def test_content_in_either_image_widens_the_window():
    """A pixel lit only in the test image (light leaking onto a black background) is
    content too: its error is in the map."""
    test, ref = boxed_pair(slice(30, 60), slice(40, 70))
    test[5, 5] = 4.0
    rows, cols = perceptual.content_window(test, ref, 10)
    assert (rows.start, cols.start) == (0, 0) and (rows.stop, cols.stop) == (70, 80)
    fmap = perceptual.flip_map(test, ref, "HDR")
    assert fmap[5, 5] > 0.1


def test_content_everywhere_or_nowhere():
    test, ref = boxed_pair(slice(5, 91), slice(5, 91))
    assert perceptual.content_window(test, ref, 10) is None  # the whole image: FLIP as it is
    black = np.zeros((16, 16, 3), np.float32)
    assert perceptual.content_window(black, black, 10) == (slice(0, 0), slice(0, 0))
    np.testing.assert_array_equal(perceptual._evaluate_window(black, black, "LDR", {}), np.zeros((16, 16)))


def test_a_rendered_scene_pair_windowed_is_the_whole_map():
    """A real pair: two_mirrors (half its frame black) by forward against planar, at 96²,
    with the exposure range flip_evaluate chooses."""
    from rasterizer import render
    from scenes import load

    scene = load("two_mirrors", width=96, height=96)
    test, ref = render(scene, "mirror").color, render(scene, "forward").color
    fmap, used = perceptual.flip_evaluate(test, ref, "HDR")
    t, r = np.clip(test, 0, None).astype(np.float32), np.clip(ref, 0, None).astype(np.float32)
    assert perceptual.content_window(t, r, 10) is not None
    np.testing.assert_array_equal(fmap, whole_map(t, r, params=used.parameters()))
    assert fmap.max() > 0.05
