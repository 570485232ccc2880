"""rawfield: camera ISP and RawNeRF toolkit."""

import atexit as _atexit

__version__ = "0.2.0"


def _release_oiio_globals() -> None:  # see rawfield._lazy._release_colour_oiio
    import sys

    if "colour.io.image" in sys.modules:
        from rawfield._lazy import _release_colour_oiio

        _release_colour_oiio()


_atexit.register(_release_oiio_globals)  # colour-science may be imported by others (colour-demosaicing ...)
