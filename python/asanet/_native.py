"""Loading of the two native modules, with a message saying how to build them when they cannot be used.

- ``asanet._C`` registers the ``torch.ops.asanet`` operators. torch's C++ ABI is not stable
  across releases, so it loads only under the torch release it was built against (any build of
  that release: ``2.13.0+cpu`` and ``2.13.0+cu126`` share the ABI the operators use), the same
  release that ``pyproject.toml`` pins.
- ``asanet._geometry`` holds the Eigen code behind :mod:`asanet.geometry` and does not link torch.

torch is imported only by :func:`load_ops_library`, so the geometry facade and the data
generator can load without it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

_BUILD_HINT = (
    "Build it against the installed torch with `pip install --no-build-isolation .` "
    "(or `bash scripts/dev_build.sh` for a source-tree build)."
)


def torch_release(version: str) -> str:
    """The release part of a torch version, without the local build label: ``2.13.0+cpu`` -> ``2.13.0``."""
    return version.split("+", 1)[0]


def load_ops_library() -> None:
    """Imports ``asanet._C``, which registers the ``torch.ops.asanet`` operators.

    Raises:
        ImportError: the extension is missing, or was built against another torch release
            (loading it would fail obscurely).
    """
    import torch

    try:
        build_info = importlib.import_module("asanet._build_info")
    except ImportError as error:
        raise ImportError(f"asanet's native operators are not built. {_BUILD_HINT}") from error
    if torch_release(build_info.TORCH_VERSION) != torch_release(torch.__version__):
        raise ImportError(
            f"asanet._C was built against torch {build_info.TORCH_VERSION} but torch "
            f"{torch.__version__} is installed. {_BUILD_HINT}"
        )
    try:
        importlib.import_module("asanet._C")
    except ImportError as error:
        raise ImportError(f"asanet._C could not be loaded ({error}). {_BUILD_HINT}") from error


def kernel_builds() -> dict[str, str]:
    """The build of each native kernel table that runs on this CPU, by table name.

    ``"DEFAULT"`` (generic), ``"AVX2"`` (AVX2 + FMA) or ``"AVX512"``: the choice that
    ``csrc/ops/common/cpu_dispatch.h`` makes from the CPU and ATen's capability
    (``ATEN_CPU_CAPABILITY=default`` selects every generic build). One table serves ``ssim`` and
    ``photometric_error``.

    Example:
        >>> sorted(kernel_builds())
        ['auto_select', 'geometric_error', 'inverse_warp', 'motion_field_pose', 'ssim']
    """
    load_ops_library()
    return dict(importlib.import_module("asanet._C").kernel_builds())


def load_geometry_library() -> ModuleType:
    """Imports and returns ``asanet._geometry`` (no torch dependency).

    Raises:
        ImportError: the extension is not built or cannot be loaded.
    """
    try:
        return importlib.import_module("asanet._geometry")
    except ImportError as error:
        raise ImportError(
            f"asanet._geometry could not be loaded ({error}). Build it with `pip install --no-build-isolation .` "
            "(or `bash scripts/dev_build.sh _geometry` for a source-tree build)."
        ) from error
