"""Input conversion for the Eigen path of :mod:`asanet.geometry`.

The Eigen functions accept numpy arrays, torch tensors (any device, not requiring grad) or
nested sequences, and compute in float64, so they are not differentiable: a tensor with
``requires_grad=True`` is refused rather than silently detached (the torch paths of
``so3_exp``, ``pose_vector_to_matrix`` and ``invert_pose`` are differentiable). Functions whose
main input is a torch tensor return torch tensors of the input's dtype and device; otherwise
numpy float64 arrays. Errors name the argument and what was expected: ``TypeError`` for a value
that is not an array of numbers or a tensor that requires grad, ``ValueError`` for a wrong shape
(:func:`asanet._validation.check_shape`).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from .._validation import check_shape, is_torch_tensor

ArrayLike = Any  # numpy array, torch tensor or nested sequence of numbers


def to_float64(name: str, value: ArrayLike) -> np.ndarray:
    """Returns ``value`` as a C-contiguous float64 numpy array (a copy only when needed).

    Raises:
        TypeError: ``value`` is not an array of real numbers, or is a torch tensor with
            ``requires_grad=True`` (the Eigen computation would cut the autograd graph).
    """
    if is_torch_tensor(value):
        if value.requires_grad:
            raise TypeError(
                f"{name} requires grad, but this function of asanet.geometry computes in float64 "
                f"numpy/Eigen and is not differentiable (so3_exp, pose_vector_to_matrix and invert_pose "
                f"are, on tensors); pass {name}.detach()"
            )
        value = value.detach().cpu().double().numpy()
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name} must be an array of numbers, got {type(value).__name__}") from error
    if array.dtype == object or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=np.float64)


def batched(name: str, value: ArrayLike, item_shape: Sequence[int], meaning: str) -> tuple[np.ndarray, bool]:
    """Converts ``value`` of shape ``item_shape`` or ``(N, *item_shape)`` to a batch.

    Returns the ``(N, *item_shape)`` float64 array and whether the input had the batch dimension.
    """
    array = to_float64(name, value)
    index = check_shape(name, array, [tuple(item_shape), (None, *item_shape)], meaning)
    if index == 0:
        return array[None], False
    return array, True


def poses_batch(name: str, value: ArrayLike) -> tuple[np.ndarray, bool]:
    """Converts ``(4, 4)``, ``(3, 4)``, ``(N, 4, 4)`` or ``(N, 3, 4)`` poses to an ``(N, r, 4)`` batch."""
    array = to_float64(name, value)
    index = check_shape(name, array, [(4, 4), (3, 4), (None, 4, 4), (None, 3, 4)], "(poses [R | t])")
    if index < 2:
        return array[None], False
    return array, True


def result_like(reference: ArrayLike) -> Callable[[np.ndarray], Any]:
    """Returns a function that gives a numpy result the array type of ``reference``."""
    if not is_torch_tensor(reference):
        return lambda result: result
    import torch  # a tensor was given, so torch is already imported

    dtype = reference.dtype if reference.dtype.is_floating_point else torch.float64
    device = reference.device
    return lambda result: torch.from_numpy(np.ascontiguousarray(result)).to(dtype=dtype, device=device)
