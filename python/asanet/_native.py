"""Loading of the native module ``asanet._C`` with a clear message when it cannot be used."""

from __future__ import annotations

import importlib

import torch

_BUILD_HINT = (
    "Build it against the installed torch with `pip install --no-build-isolation .` "
    "(or `bash scripts/dev_build.sh` for a source-tree build)."
)


def load_ops_library() -> None:
    """Imports ``asanet._C``, which registers the ``torch.ops.asanet`` operators.

    Raises:
        ImportError: the extension is missing, or was built against another torch version
            (torch's C++ ABI is not stable across versions, so loading it would fail obscurely).
    """
    try:
        build_info = importlib.import_module("asanet._build_info")
    except ImportError as error:
        raise ImportError(f"asanet's native operators are not built. {_BUILD_HINT}") from error
    if build_info.TORCH_VERSION != torch.__version__:
        raise ImportError(
            f"asanet._C was built against torch {build_info.TORCH_VERSION} but torch "
            f"{torch.__version__} is installed. {_BUILD_HINT}"
        )
    try:
        importlib.import_module("asanet._C")
    except ImportError as error:
        raise ImportError(f"asanet._C could not be loaded ({error}). {_BUILD_HINT}") from error
