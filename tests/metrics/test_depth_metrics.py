"""Depth metrics against an independent transcription of Monodepth2's evaluation (docs/evaluation.md, depth)."""

import math

import numpy as np
import pytest
import torch

from asanet.metrics import (
    DEPTH_METRIC_NAMES,
    DepthMetricAccumulator,
    compute_depth_errors,
    garg_crop_mask,
    image_depth_metrics,
)

MIN_DEPTH, MAX_DEPTH = 1e-3, 80.0


def monodepth2_compute_errors(gt, pred):
    """Monodepth2 ``evaluate_depth.compute_errors``, transcribed verbatim."""
    thresh = np.maximum((gt / pred), (pred / gt))
    a1 = (thresh < 1.25).mean()
    a2 = (thresh < 1.25**2).mean()
    a3 = (thresh < 1.25**3).mean()

    rmse = (gt - pred) ** 2
    rmse = np.sqrt(rmse.mean())

    rmse_log = (np.log(gt) - np.log(pred)) ** 2
    rmse_log = np.sqrt(rmse_log.mean())

    abs_rel = np.mean(np.abs(gt - pred) / gt)

    sq_rel = np.mean(((gt - pred) ** 2) / gt)

    return abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3


def monodepth2_image(pred_depth, gt_depth, median_scaling=True, garg_crop=True):
    """The per-image body of Monodepth2's ``evaluate`` loop (depth instead of disparity)."""
    gt_height, gt_width = gt_depth.shape[:2]
    if garg_crop:
        mask = np.logical_and(gt_depth > MIN_DEPTH, gt_depth < MAX_DEPTH)
        crop = np.array(
            [0.40810811 * gt_height, 0.99189189 * gt_height, 0.03594771 * gt_width, 0.96405229 * gt_width]
        ).astype(np.int32)
        crop_mask = np.zeros(mask.shape)
        crop_mask[crop[0] : crop[1], crop[2] : crop[3]] = 1
        mask = np.logical_and(mask, crop_mask)
    else:
        mask = gt_depth > 0
        mask = np.logical_and(mask, np.logical_and(gt_depth > MIN_DEPTH, gt_depth < MAX_DEPTH))
    pred_depth = pred_depth[mask]
    gt_depth = gt_depth[mask]
    ratio = 1.0
    if median_scaling:
        ratio = np.median(gt_depth) / np.median(pred_depth)
        pred_depth *= ratio
    pred_depth[pred_depth < MIN_DEPTH] = MIN_DEPTH
    pred_depth[pred_depth > MAX_DEPTH] = MAX_DEPTH
    return monodepth2_compute_errors(gt_depth, pred_depth), ratio


def random_scene(rng, height=12, width=20, missing=0.4):
    """A sparse ground truth (0 = not measured, a few beyond 80 m) and a noisy prediction."""
    gt = rng.uniform(1.0, 90.0, size=(height, width))
    gt[rng.random((height, width)) < missing] = 0.0
    pred = gt * rng.uniform(0.5, 1.6, size=(height, width)) + rng.uniform(0.1, 5.0)
    pred[gt == 0] = rng.uniform(1.0, 50.0, size=int((gt == 0).sum()))
    return pred, gt


@pytest.mark.parametrize("seed", range(5))
def test_compute_depth_errors_matches_monodepth2(seed):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0.5, 80.0, size=500)
    pred = gt * np.exp(rng.normal(0.0, 0.3, size=500))
    reference = monodepth2_compute_errors(gt, pred)
    errors = compute_depth_errors(gt, pred)
    assert tuple(errors) == DEPTH_METRIC_NAMES
    for name, expected in zip(DEPTH_METRIC_NAMES, reference):
        assert isinstance(errors[name], float)
        assert errors[name] == pytest.approx(float(expected), rel=1e-12, abs=1e-12), name
    # Thresholds actually discriminate on this data (a test of a1..a3 that cannot pass vacuously).
    assert 0.0 < errors["a1"] < errors["a2"] < errors["a3"] <= 1.0


def test_compute_depth_errors_float64_from_float32_tensors():
    rng = np.random.default_rng(7)
    gt = rng.uniform(1.0, 50.0, size=300).astype(np.float32)
    pred = (gt * rng.uniform(0.8, 1.2, size=300)).astype(np.float32)
    reference = monodepth2_compute_errors(gt.astype(np.float64), pred.astype(np.float64))
    errors = compute_depth_errors(torch.from_numpy(gt), torch.from_numpy(pred))
    for name, expected in zip(DEPTH_METRIC_NAMES, reference):
        assert errors[name] == pytest.approx(float(expected), rel=1e-12, abs=1e-12), name


def test_thresholds_are_strict():
    # 5 / 4 == 1.25 exactly and 25 / 16 == 1.25**2 exactly: both fall outside (strict "<").
    errors = compute_depth_errors(np.array([4.0, 16.0, 10.0]), np.array([5.0, 25.0, 10.0]))
    assert errors["a1"] == pytest.approx(1 / 3)
    assert errors["a2"] == pytest.approx(2 / 3)
    assert errors["a3"] == 1.0


def test_compute_depth_errors_rejects_bad_input():
    with pytest.raises(ValueError, match=r"pred: expected shape \(3,\).*got \(4,\)"):
        compute_depth_errors(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match=r"gt: expected shape \(N,\), got \(2, 2\)"):
        compute_depth_errors(np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="gt: expected at least one pixel"):
        compute_depth_errors(np.ones(0), np.ones(0))
    with pytest.raises(TypeError, match="gt: expected a numpy array or torch tensor"):
        compute_depth_errors([1.0], np.ones(1))


def test_garg_crop_kitti_indices():
    mask = garg_crop_mask(375, 1242)
    assert mask.shape == (375, 1242) and mask.dtype == np.bool_
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (153, 371, 44, 1197)
    assert mask.sum() == (371 - 153) * (1197 - 44)  # a rectangle
    with pytest.raises(ValueError, match="width: expected a positive integer, got 0"):
        garg_crop_mask(375, 0)


@pytest.mark.parametrize("height, width", [(192, 640), (1000, 1000), (7, 13)])
def test_garg_crop_matches_monodepth2(height, width):
    crop = np.array([0.40810811 * height, 0.99189189 * height, 0.03594771 * width, 0.96405229 * width]).astype(np.int32)
    expected = np.zeros((height, width), dtype=bool)
    expected[crop[0] : crop[1], crop[2] : crop[3]] = True
    np.testing.assert_array_equal(garg_crop_mask(height, width), expected)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("median_scaling", [True, False])
@pytest.mark.parametrize("garg_crop", [True, False])
def test_image_metrics_match_monodepth2(seed, median_scaling, garg_crop):
    rng = np.random.default_rng(100 + seed)
    pred, gt = random_scene(rng, height=40, width=60)
    result = image_depth_metrics(torch.from_numpy(pred), gt[None], median_scaling=median_scaling, garg_crop=garg_crop)
    assert result is not None
    metrics, ratio = result
    reference, reference_ratio = monodepth2_image(pred.copy(), gt, median_scaling, garg_crop)
    assert ratio == pytest.approx(reference_ratio, rel=1e-12)
    for name, expected in zip(DEPTH_METRIC_NAMES, reference):
        assert metrics[name] == pytest.approx(float(expected), rel=1e-12, abs=1e-12), name


def test_median_scaling_makes_scaled_prediction_exact():
    rng = np.random.default_rng(3)
    gt = rng.uniform(2.0, 60.0, size=(8, 10))
    metrics, ratio = image_depth_metrics(gt * 0.037, gt)
    assert ratio == pytest.approx(1.0 / 0.037, rel=1e-12)
    assert metrics["abs_rel"] < 1e-12 and metrics["rmse"] < 1e-10
    assert metrics["a1"] == 1.0
    unscaled, unit_ratio = image_depth_metrics(gt * 0.037, gt, median_scaling=False)
    assert unit_ratio == 1.0
    assert unscaled["abs_rel"] == pytest.approx(1.0 - 0.037, rel=1e-9)


def test_prediction_is_clamped():
    gt = np.full((2, 2), 10.0)
    pred = np.array([[1e-6, 500.0], [10.0, 10.0]])
    metrics, _ = image_depth_metrics(pred, gt, median_scaling=False)
    clamped = np.array([MIN_DEPTH, MAX_DEPTH, 10.0, 10.0])
    expected = monodepth2_compute_errors(np.full(4, 10.0), clamped)
    assert metrics["rmse"] == pytest.approx(float(expected[2]), rel=1e-12)
    # Without the clamp the 500 m pixel would dominate the RMSE.
    assert metrics["rmse"] < 40.0
    # Custom bounds clamp as well.
    bounded, _ = image_depth_metrics(pred, gt, median_scaling=False, min_depth=5.0, max_depth=20.0)
    expected = monodepth2_compute_errors(np.full(4, 10.0), np.array([5.0, 20.0, 10.0, 10.0]))
    assert bounded["sq_rel"] == pytest.approx(float(expected[1]), rel=1e-12)


def test_ground_truth_range_selects_pixels():
    gt = np.array([[0.0, 5.0], [80.0, 100.0]])  # only 5 m is valid (80 is excluded, < max)
    pred = np.array([[1.0, 5.0], [7.0, 9.0]])
    metrics, _ = image_depth_metrics(pred, gt, median_scaling=False)
    assert metrics["abs_rel"] == 0.0


def test_mask_selects_pixels():
    gt = np.full((3, 4), 10.0)
    pred = np.full((3, 4), 10.0)
    pred[:, 2:] = 20.0  # wrong on the right half
    left = np.zeros((3, 4), dtype=bool)
    left[:, :2] = True
    metrics, _ = image_depth_metrics(pred, gt, left, median_scaling=False)
    assert metrics["abs_rel"] == 0.0
    metrics, _ = image_depth_metrics(pred, gt, torch.from_numpy(~left)[None], median_scaling=False)
    assert metrics["abs_rel"] == pytest.approx(1.0)
    metrics, _ = image_depth_metrics(pred, gt, median_scaling=False)
    assert metrics["abs_rel"] == pytest.approx(0.5)


def test_image_metrics_none_without_valid_pixel():
    assert image_depth_metrics(np.ones((4, 5)), np.zeros((4, 5))) is None
    gt = np.full((4, 5), 3.0)
    assert image_depth_metrics(np.ones((4, 5)), gt, np.zeros((4, 5), dtype=bool)) is None


def test_image_metrics_rejects_bad_input():
    gt = np.ones((4, 5))
    with pytest.raises(ValueError, match=r"pred_depth: expected shape \(4, 5\).*got \(4, 6\)"):
        image_depth_metrics(np.ones((4, 6)), gt)
    with pytest.raises(ValueError, match=r"gt_depth: expected shape \(H, W\).*got \(2, 4, 5\)"):
        image_depth_metrics(np.ones((2, 4, 5)), np.ones((2, 4, 5)))
    with pytest.raises(ValueError, match=r"mask: expected shape \(4, 5\).*got \(5, 4\)"):
        image_depth_metrics(gt, gt, np.ones((5, 4), dtype=bool))
    with pytest.raises(TypeError, match="mask: expected dtype bool, got float64"):
        image_depth_metrics(gt, gt, np.ones((4, 5)))
    with pytest.raises(ValueError, match="max_depth: expected a finite number > min_depth"):
        image_depth_metrics(gt, gt, max_depth=1e-4)
    with pytest.raises(ValueError, match="pred_depth: expected a positive finite median"):
        image_depth_metrics(np.zeros((4, 5)), gt)


def test_accumulator_averages_per_image_not_per_pixel():
    rng = np.random.default_rng(11)
    batches = []
    for _ in range(3):
        pred = np.empty((2, 1, 40, 60))
        gt = np.empty((2, 1, 40, 60))
        for index in range(2):
            pred[index, 0], gt[index, 0] = random_scene(rng, 40, 60, missing=rng.uniform(0.1, 0.9))
        batches.append((pred, gt))
    gt_empty = np.zeros((1, 1, 40, 60))
    accumulator = DepthMetricAccumulator(garg_crop=True)
    for pred, gt in batches:
        accumulator.add(torch.from_numpy(pred).float(), torch.from_numpy(gt).float())
    accumulator.add(np.ones((1, 1, 40, 60)), gt_empty)
    result = accumulator.result()

    scaled, unscaled, ratios, pixels = [], [], [], []
    for pred, gt in batches:
        for index in range(2):
            p32 = pred[index, 0].astype(np.float32).astype(np.float64)
            g32 = gt[index, 0].astype(np.float32).astype(np.float64)
            errors, ratio = monodepth2_image(p32.copy(), g32, True, True)
            scaled.append(errors)
            ratios.append(ratio)
            unscaled.append(monodepth2_image(p32.copy(), g32, False, True)[0])
            pixels.append(np.count_nonzero((g32 > MIN_DEPTH) & (g32 < MAX_DEPTH)))
    assert result["images"] == 6 and result["images_skipped"] == 1
    scaled_mean = np.array(scaled).mean(0)
    unscaled_mean = np.array(unscaled).mean(0)
    for index, name in enumerate(DEPTH_METRIC_NAMES):
        assert result["median_scaled"][name] == pytest.approx(scaled_mean[index], rel=1e-12)
        assert result["unscaled"][name] == pytest.approx(unscaled_mean[index], rel=1e-12)
    ratios = np.array(ratios)
    assert result["scale_ratio_median"] == pytest.approx(np.median(ratios), rel=1e-12)
    assert result["scale_ratio_std"] == pytest.approx(np.std(ratios / np.median(ratios)), rel=1e-12)
    # Images have different valid-pixel counts, so a per-pixel mean would differ.
    assert len(set(pixels)) > 1
    weights = np.array(pixels, dtype=np.float64) / sum(pixels)
    per_pixel_like = (np.array(scaled)[:, 0] * weights).sum()
    assert abs(per_pixel_like - result["median_scaled"]["abs_rel"]) > 1e-6


def test_accumulator_mask_and_reset():
    gt = np.full((2, 1, 3, 4), 10.0)
    pred = gt.copy()
    pred[:, :, :, 2:] = 20.0
    mask = np.zeros((2, 3, 4), dtype=bool)
    mask[:, :, :2] = True
    accumulator = DepthMetricAccumulator()
    accumulator.add(pred, gt, mask)
    assert accumulator.result()["unscaled"]["abs_rel"] == 0.0
    accumulator.reset()
    accumulator.add(pred, gt, mask[:, None])
    accumulator.add(pred, gt, ~mask[:, None])
    result = accumulator.result()
    assert result["images"] == 4
    assert result["unscaled"]["abs_rel"] == pytest.approx(0.5)


def test_accumulator_empty_is_nan():
    accumulator = DepthMetricAccumulator()
    result = accumulator.result()
    assert result["images"] == 0 and result["images_skipped"] == 0
    assert all(math.isnan(value) for value in result["median_scaled"].values())
    assert all(math.isnan(value) for value in result["unscaled"].values())
    assert math.isnan(result["scale_ratio_median"]) and math.isnan(result["scale_ratio_std"])
    accumulator.add(torch.ones(2, 1, 3, 3), torch.zeros(2, 1, 3, 3))  # all-zero gt: skipped
    result = accumulator.result()
    assert result["images"] == 0 and result["images_skipped"] == 2
    assert math.isnan(result["median_scaled"]["abs_rel"])


def test_accumulator_rejects_bad_shapes():
    accumulator = DepthMetricAccumulator()
    with pytest.raises(ValueError, match=r"gt_depth: expected shape \(B, 1, H, W\), got \(2, 3"):
        accumulator.add(np.ones((2, 1, 3, 3)), np.ones((2, 3, 3)))
    with pytest.raises(ValueError, match=r"pred_depth: expected batch size 2 .*got \(3, 1, 3, 3\)"):
        accumulator.add(np.ones((3, 1, 3, 3)), np.ones((2, 1, 3, 3)))
    with pytest.raises(ValueError, match=r"pred_depth: expected shape \(3, 3\).*got \(1, 4, 4\)"):
        accumulator.add(np.ones((2, 1, 4, 4)), np.ones((2, 1, 3, 3)))
    with pytest.raises(ValueError, match=r"mask: expected batch size 2 .*got \(1, 3, 3\)"):
        accumulator.add(np.ones((2, 1, 3, 3)), np.ones((2, 1, 3, 3)), np.ones((1, 3, 3), bool))
    with pytest.raises(ValueError, match="min_depth: expected a positive finite number"):
        DepthMetricAccumulator(min_depth=0.0)
