"""Input conversion and shape checks at the boundary of :mod:`asanet.geometry`.

Every public function accepts numpy arrays, torch tensors (any device, not requiring grad) or
nested sequences, and computes in float64 with the Eigen module, so nothing here is
differentiable: a tensor with ``requires_grad=True`` is refused rather than silently detached
(:func:`asanet.networks.pose_vector_to_matrix` is the differentiable pose exponential). Functions whose main input is a torch
tensor return torch tensors of the input's dtype and device; otherwise numpy float64 arrays.
Errors name the argument and what was expected: ``TypeError`` for a value that is not an array
of numbers or a tensor that requires grad, ``ValueError`` for a wrong shape.
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import numpy as np

ArrayLike = Any  # numpy array, torch tensor or nested sequence of numbers


def is_torch_tensor(value: object) -> bool:
    # Checked by type name so that numpy-only callers never import torch.
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def to_float64(name: str, value: ArrayLike) -> np.ndarray:
    """Returns ``value`` as a C-contiguous float64 numpy array (a copy only when needed).

    Raises:
        TypeError: ``value`` is not an array of real numbers, or is a torch tensor with
            ``requires_grad=True`` (the Eigen computation would cut the autograd graph).
    """
    if is_torch_tensor(value):
        if value.requires_grad:
            raise TypeError(
                f"{name} requires grad, but asanet.geometry computes in float64 numpy/Eigen and is "
                f"not differentiable; use asanet.networks.pose_vector_to_matrix for a differentiable "
                f"pose exponential, or pass {name}.detach()"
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


def format_shape(pattern: Sequence[Optional[int]]) -> str:
    """A shape as Python prints tuples, ``None`` as ``*``: ``(6,)``, ``(*, 6)``, ``(4, 4)``."""
    sizes = ["*" if size is None else str(size) for size in pattern]
    return "(" + ", ".join(sizes) + ("," if len(sizes) == 1 else "") + ")"


def check_shape(name: str, array: np.ndarray, patterns: Sequence[Sequence[Optional[int]]], meaning: str) -> int:
    """Checks ``array.shape`` against one of ``patterns`` (None matches any size); returns its index.

    ``meaning`` is a parenthesised hint appended to the message, e.g. ``"(rotation matrices)"``.
    """
    for index, pattern in enumerate(patterns):
        if array.ndim == len(pattern) and all(want is None or want == got for want, got in zip(pattern, array.shape)):
            return index
    expected = " or ".join(format_shape(pattern) for pattern in patterns)
    raise ValueError(f"{name} must have shape {expected} {meaning}, got shape {array.shape}")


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
