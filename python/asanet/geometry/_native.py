"""Loading of the Eigen module ``asanet._geometry`` with a clear message when it is missing."""

from __future__ import annotations

import importlib
from types import ModuleType

_BUILD_HINT = (
    "Build it with `pip install --no-build-isolation .` "
    "(or `bash scripts/dev_build.sh _geometry` for a source-tree build)."
)


def load_geometry_library() -> ModuleType:
    """Imports and returns ``asanet._geometry`` (no torch dependency).

    Raises:
        ImportError: the extension is not built or cannot be loaded.
    """
    try:
        return importlib.import_module("asanet._geometry")
    except ImportError as error:
        raise ImportError(f"asanet._geometry could not be loaded ({error}). {_BUILD_HINT}") from error


native = load_geometry_library()
