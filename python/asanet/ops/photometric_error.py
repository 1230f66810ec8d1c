"""``asanet.ops.photometric_error``: SSIM + L1 appearance error in one pass (docs/operators.md,
photometric_error)."""

from __future__ import annotations

import torch

from .._validation import check_real
from . import reference
from ._dispatch import dispatch
from ._fake import empty_gradients
from .ssim import check_image_pair


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Photometric error of paper eq. 2 (Monodepth2's ``alpha = 0.85`` SSIM + L1 mix).

    ``pe = alpha * mean_c clamp((1 - SSIM)/2, 0, 1) + (1 - alpha) * mean_c |pred - target|``.

    Args:
        pred: ``(B, C, H, W)`` synthesised image in [0, 1].
        target: ``(B, C, H, W)`` target image.
        alpha: weight of the SSIM term, in [0, 1] (the objective passes its
            ``ObjectiveConfig.ssim_weight`` here, named for what it weighs).

    Returns:
        ``(B, 1, H, W)`` error per pixel, differentiable in ``pred`` and ``target``.

    Example:
        >>> image = torch.rand(2, 3, 8, 8)
        >>> photometric_error(image, image).abs().max().item() < 1e-6
        True
    """
    op = "asanet.photometric_error"
    try:
        alpha = check_real("alpha", alpha, 0, 1, op=op)
    except (TypeError, ValueError):
        check_image_pair(op, "pred", pred, "target", target)  # the images' messages first, as the op gives them
        raise
    return dispatch(
        (pred, target), lambda: check_image_pair(op, "pred", pred, "target", target),
        native=lambda: torch.ops.asanet.photometric_error(pred, target, alpha),
        reference=lambda: reference.photometric_error(pred, target, alpha),
    )


@torch.library.register_fake("asanet::photometric_error")
def _photometric_error_fake(pred, target, alpha):
    batch, _, height, width = pred.shape
    return pred.new_empty((batch, 1, height, width))


@torch.library.register_fake("asanet::_photometric_error_backward")
def _photometric_error_backward_fake(grad, pred, target, alpha, output_mask):
    return empty_gradients((pred, target), output_mask)

