"""Input checks at the boundary of the package: the one home of :func:`describe` and of the
tensor, array, shape, size and number checks that ``asanet.ops``, ``asanet.networks``,
``asanet.geometry``, ``asanet.data`` and the losses share (``asanet.networks`` keeps only the
rule of its domain, image sides that are multiples of 32, built on these).

The rule everywhere: ``TypeError`` for a value of the wrong type or dtype, ``ValueError`` for a
wrong shape, size, device or value; the message names the argument, what was expected and what
was given. The checks that take ``op`` start the message with it (``"asanet.ssim: x must ..."``),
as the operators' messages do; the C++ ops run the same checks with the same messages
(``csrc/ops/common/checks.h``), so that a direct ``torch.ops.asanet`` call fails as the Python
wrapper does. Only the standard library is imported here, and torch only inside the checks that
take tensors, so numpy-only callers (the geometry facade, the synthetic generator) never load it.
"""

from __future__ import annotations

import math
import numbers
import os
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, Union

#: A shape pattern: sizes to match exactly, ``None`` (printed ``*``) or a name such as ``"H"``
#: for any size, and a leading ``...`` for any number of leading dimensions.
ShapePattern = Sequence[Any]


def is_torch_tensor(value: object) -> bool:
    """Whether ``value`` is a torch tensor, decided without importing torch."""
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def describe(value: Any) -> str:
    """``shape (..), dtype .., device ..`` of a tensor; ``shape (..)`` of a numpy array."""
    if is_torch_tensor(value):
        return f"shape {tuple(value.shape)}, dtype {value.dtype}, device {value.device}"
    return f"shape {tuple(value.shape)}"


def format_shape(pattern: ShapePattern) -> str:
    """A shape pattern as Python prints tuples, ``None`` as ``*``: ``(6,)``, ``(*, 6)``, ``(..., 3, H, W)``."""
    sizes = ["*" if size is None else "..." if size is Ellipsis else str(size) for size in pattern]
    return "(" + ", ".join(sizes) + ("," if len(sizes) == 1 else "") + ")"


def shape_matches(shape: Sequence[int], pattern: ShapePattern) -> bool:
    """Whether ``shape`` fits ``pattern`` (see :data:`ShapePattern`)."""
    if len(pattern) > 0 and pattern[0] is Ellipsis:
        pattern = pattern[1:]
        if len(shape) < len(pattern):
            return False
        shape = shape[len(shape) - len(pattern):]
    elif len(shape) != len(pattern):
        return False
    return all(not isinstance(want, int) or want == got for want, got in zip(pattern, shape))


def _prefix(op: str) -> str:
    """``"asanet.ssim: "`` for ``op="asanet.ssim"``; nothing without an operator."""
    return f"{op}: " if op else ""


def check_shape(
    name: str, value: Any, patterns: Union[ShapePattern, Sequence[ShapePattern]], meaning: str = "", *, op: str = ""
) -> int:
    """Checks ``value.shape`` against one pattern or one of several; returns the index of the match.

    ``meaning`` is a parenthesised hint appended to the message, e.g. ``"(rotation matrices)"``;
    ``op`` starts the message.

    Example:
        >>> import numpy as np
        >>> check_shape("K", np.eye(3), [(3, 3), (None, 3, 3)])
        0
        >>> check_shape("K", np.eye(4), (3, 3), "(intrinsics)")
        Traceback (most recent call last):
        ...
        ValueError: K must have shape (3, 3) (intrinsics), got shape (4, 4)
    """
    single = len(patterns) == 0 or not isinstance(patterns[0], (list, tuple))
    candidates = [patterns] if single else list(patterns)
    shape = tuple(value.shape)
    for index, pattern in enumerate(candidates):
        if shape_matches(shape, pattern):
            return index
    expected = " or ".join(format_shape(pattern) for pattern in candidates)
    hint = f" {meaning}" if meaning else ""
    raise ValueError(f"{_prefix(op)}{name} must have shape {expected}{hint}, got {describe(value)}")


def check_tensor(
    name: str,
    value: object,
    ndims: Optional[Sequence[int]] = None,
    *,
    float32_or_float64: bool = False,
    non_empty: bool = False,
    op: str = "",
) -> Any:
    """Checks ``value`` is a floating-point torch tensor; returns it.

    Args:
        name: the argument's name, for the message.
        value: what was passed.
        ndims: the ranks allowed, or None for any.
        float32_or_float64: allow only those two dtypes (the native kernels' types) rather
            than any floating-point dtype.
        non_empty: refuse tensors with no elements.
        op: the operator whose argument this is, to start the message.
    """
    prefix = _prefix(op)
    if not is_torch_tensor(value):
        raise TypeError(f"{prefix}{name} must be a torch.Tensor, got {type(value).__name__}")
    if float32_or_float64:
        import torch  # a tensor was given, so torch is already loaded

        if value.dtype not in (torch.float32, torch.float64):
            raise TypeError(f"{prefix}{name} must be float32 or float64, got {value.dtype}")
    elif not value.is_floating_point():
        raise TypeError(f"{prefix}{name} must be a floating-point torch.Tensor, got dtype {value.dtype}")
    if ndims is not None and value.dim() not in ndims:
        ranks = " or ".join(str(n) for n in ndims)
        raise ValueError(f"{prefix}{name} must have {ranks} dimensions, got {describe(value)}")
    if non_empty and value.numel() == 0:
        raise ValueError(f"{prefix}{name} must not be empty, got {describe(value)}")
    return value


def check_min_image_size(name: str, images: Any, op: str = "") -> None:
    """Checks that ``images`` (``(..., H, W)``) has ``H, W >= 2``: bilinear sampling with
    ``align_corners=True`` and a reflection padding of 1 need two pixels along each axis."""
    height, width = images.shape[-2:]
    if height < 2 or width < 2:
        raise ValueError(f"{_prefix(op)}{name} must be at least 2x2 pixels (H, W >= 2), got {describe(images)}")


def check_same_device_and_dtype(named: Iterable[tuple[str, Any]], op: str = "") -> None:
    """Checks that all given tensors (None entries are skipped) share the first one's device and dtype.

    ``op`` prefixes the message (``"asanet.inverse_warp: ..."``), as the operators' checks do.
    """
    prefix = _prefix(op)
    present = [(name, tensor) for name, tensor in named if tensor is not None]
    first_name, first = present[0]
    for name, tensor in present[1:]:
        if tensor.device != first.device:
            raise ValueError(
                f"{prefix}{name} is on {tensor.device} but {first_name} is on {first.device}; "
                "all inputs must be on the same device"
            )
        if tensor.dtype != first.dtype:
            raise TypeError(
                f"{prefix}{name} has dtype {tensor.dtype} but {first_name} has {first.dtype}; "
                "all inputs must have the same dtype"
            )


def check_size(name: str, size: object, minimum: int = 1) -> tuple[int, int]:
    """Checks an image size ``(width, height)`` in pixels: two whole numbers ``>= minimum``.

    Returns:
        ``(width, height)`` as Python ints.

    Example:
        >>> check_size("size", (640, 192))
        (640, 192)
    """
    try:
        width, height = size
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name} must be a (width, height) pair of whole numbers, got {size!r}") from error
    for value in (width, height):
        whole = isinstance(value, numbers.Integral) or (isinstance(value, float) and value.is_integer())
        if isinstance(value, bool) or not whole:
            raise TypeError(f"{name} must be a (width, height) pair of whole numbers, got {size!r}")
    if width < minimum or height < minimum:
        raise ValueError(f"{name} must be a (width, height) with both at least {minimum}, got {size!r}")
    return int(width), int(height)


def check_integer(name: str, value: object, minimum: Optional[int] = None) -> int:
    """Checks ``value`` is a whole number (a Python or numpy int, not a bool), at least ``minimum``.

    Returns:
        ``value`` as a Python int.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def check_real(
    name: str,
    value: object,
    low: Optional[float] = None,
    high: Optional[float] = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    op: str = "",
) -> float:
    """Checks ``value`` is a finite real number (not a bool) in the interval from ``low`` to ``high``.

    The bounds are included unless ``low_open`` / ``high_open``; None leaves that side unbounded;
    ``op`` starts the message.

    Returns:
        ``value`` as a Python float.

    Example:
        >>> check_real("alpha", 1.5, 0, 1)
        Traceback (most recent call last):
        ...
        ValueError: alpha must be a finite number in [0, 1], got 1.5
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        expected = _interval_text(low, high, low_open, high_open)
        raise TypeError(f"{_prefix(op)}{name} must be {expected}, got {type(value).__name__}")
    number = float(value)
    within = math.isfinite(number)
    if within and low is not None:
        within = number > low if low_open else number >= low
    if within and high is not None:
        within = number < high if high_open else number <= high
    if not within:
        expected = _interval_text(low, high, low_open, high_open)
        raise ValueError(f"{_prefix(op)}{name} must be {expected}, got {value!r}")
    return number


def _interval_text(low: Optional[float], high: Optional[float], low_open: bool, high_open: bool) -> str:
    """What :func:`check_real` expected, in words: ``a finite number in [0, 1]``, ``a positive
    finite number``, ... (formatted only for a message: the operators check on every call)."""
    if low is None and high is None:
        return "a finite number"
    if high is None:
        positive = low == 0 and low_open
        return "a positive finite number" if positive else f"a finite number {'>' if low_open else '>='} {low}"
    if low is None:
        return f"a finite number {'<' if high_open else '<='} {high}"
    return f"a finite number in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def read_text(path: Union[str, os.PathLike], what: str = "file") -> str:
    """The text of ``path`` as UTF-8 (the one way the package reads its text inputs).

    Raises:
        ValueError: ``path`` is not UTF-8 text (a binary file, say), naming it; Python's own
            ``UnicodeDecodeError`` names neither the file nor what was expected.
        OSError: ``path`` cannot be read (FileNotFoundError, IsADirectoryError, ...).
    """
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{path}: not a text {what} (UTF-8 expected; byte {error.start} is {error.object[error.start]:#04x})"
        ) from None
