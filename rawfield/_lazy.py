"""Lazy imports of heavy optional-at-start-up libraries (keeps ``rawfield --help`` instant)."""

from __future__ import annotations

import warnings
from types import ModuleType


def colour() -> ModuleType:
    """Import colour-science without its matplotlib-missing warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Matplotlib.*")
        import colour as _colour
    return _colour


def oiio() -> ModuleType:
    """Import OpenImageIO."""
    import OpenImageIO

    return OpenImageIO
