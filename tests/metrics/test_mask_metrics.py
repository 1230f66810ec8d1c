"""Moving-object mask metrics on hand-made masks with known counts."""

import math

import numpy as np
import pytest
import torch

from asanet.metrics import MASK_METRIC_NAMES, MaskMetricAccumulator, mask_metrics


def hand_masks():
    """A 4x5 pair: TP = 3, FP = 2, FN = 1, TN = 14."""
    pred = np.zeros((4, 5), dtype=np.uint8)
    true = np.zeros((4, 5), dtype=np.uint8)
    pred[0, 0:3] = 1  # TP TP TP (true covers them)
    true[0, 0:3] = 1
    pred[1, 4] = 1  # FP
    pred[3, 0] = 7  # FP (nonzero counts as 1)
    true[2, 2] = 1  # FN
    return pred, true


def test_hand_made_counts_and_ratios():
    pred, true = hand_masks()
    metrics = mask_metrics(pred, true)
    assert set(metrics) == set(MASK_METRIC_NAMES)
    assert (metrics["true_positive"], metrics["false_positive"], metrics["false_negative"]) == (
        3,
        2,
        1,
    )
    assert metrics["precision"] == pytest.approx(3 / 5)
    assert metrics["recall"] == pytest.approx(3 / 4)
    assert metrics["iou"] == pytest.approx(3 / 6)


def test_tensors_bool_and_float_masks():
    pred, true = hand_masks()
    pred_tensor = torch.from_numpy(pred).bool()[None, None]
    metrics = mask_metrics(pred_tensor, torch.from_numpy(true).float()[None, None])
    assert metrics["iou"] == pytest.approx(0.5)
    swapped = mask_metrics(true, pred)  # precision and recall exchange roles
    assert swapped["precision"] == pytest.approx(3 / 4)
    assert swapped["recall"] == pytest.approx(3 / 5)


def test_perfect_and_disjoint():
    mask = np.eye(4, dtype=bool)
    perfect = mask_metrics(mask, mask)
    assert perfect["precision"] == perfect["recall"] == perfect["iou"] == 1.0
    disjoint = mask_metrics(mask, ~mask)
    assert disjoint["precision"] == disjoint["recall"] == disjoint["iou"] == 0.0


def test_undefined_ratios_are_nan():
    empty = np.zeros((3, 3), dtype=bool)
    some = empty.copy()
    some[1, 1] = True
    both_empty = mask_metrics(empty, empty)
    assert all(math.isnan(both_empty[name]) for name in ("precision", "recall", "iou"))
    assert both_empty["true_positive"] == both_empty["false_positive"] == 0
    nothing_predicted = mask_metrics(empty, some)
    assert math.isnan(nothing_predicted["precision"])
    assert nothing_predicted["recall"] == 0.0 and nothing_predicted["iou"] == 0.0
    nothing_true = mask_metrics(some, empty)
    assert math.isnan(nothing_true["recall"]) and nothing_true["precision"] == 0.0


def test_accumulator_micro_average():
    pred, true = hand_masks()
    accumulator = MaskMetricAccumulator()
    assert math.isnan(accumulator.result()["iou"])
    accumulator.add(pred, true)  # TP 3, FP 2, FN 1
    accumulator.add(np.ones((2, 2)), np.ones((2, 2)))  # TP 4
    accumulator.add(np.zeros(3), np.ones(3))  # FN 3
    result = accumulator.result()
    counts = (result["true_positive"], result["false_positive"], result["false_negative"])
    assert counts == (7, 2, 4)
    assert result["precision"] == pytest.approx(7 / 9)
    assert result["recall"] == pytest.approx(7 / 11)
    assert result["iou"] == pytest.approx(7 / 13)
    # Micro, not the mean of per-image IoUs (0.5, 1.0, 0.0).
    assert result["iou"] != pytest.approx(0.5)
    accumulator.reset()
    assert accumulator.result()["true_positive"] == 0


def test_rejects_bad_input():
    with pytest.raises(ValueError, match=r"pred_mask: expected shape \(3, 3\).*got \(3, 4\)"):
        mask_metrics(np.ones((3, 4)), np.ones((3, 3)))
    with pytest.raises(TypeError, match="true_mask: expected a numpy array or torch tensor"):
        mask_metrics(np.ones(3), [1, 1, 1])
    with pytest.raises(ValueError, match="pred_mask: expected shape"):
        MaskMetricAccumulator().add(np.ones(2), np.ones(3))
