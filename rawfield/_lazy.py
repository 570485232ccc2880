"""Lazy imports of heavy optional-at-start-up libraries (keeps ``rawfield --help`` instant)."""

from __future__ import annotations

import atexit
import contextlib
import gc
import sys
import warnings
from types import ModuleType


def colour() -> ModuleType:
    """Import colour-science without its matplotlib-missing warning, and without the nanobind
    "leaked instances" report at exit that its OpenImageIO constants would cause (see
    :func:`_release_colour_oiio`)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Matplotlib.*")
        import colour as _colour
    global _RELEASE_REGISTERED
    if not _RELEASE_REGISTERED:
        atexit.register(_release_colour_oiio)
        _RELEASE_REGISTERED = True
    return _colour


_RELEASE_REGISTERED = False


def _release_colour_oiio() -> None:
    """colour-science's ``colour.io.image`` keeps OpenImageIO objects (bit-depth mappings, type
    descriptors) in module globals. They outlive OpenImageIO's nanobind types at interpreter exit, so
    nanobind prints 20+ "leaked" lines that read like a crash. Drop those globals before exit."""
    module = sys.modules.get("colour.io.image")
    if module is not None:
        for name in [n for n in vars(module) if not n.startswith("__")]:
            with contextlib.suppress(AttributeError, TypeError):
                delattr(module, name)
    gc.collect()


def oiio() -> ModuleType:
    """Import OpenImageIO."""
    import OpenImageIO

    return OpenImageIO
