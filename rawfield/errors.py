"""Typed errors for the whole toolkit.

Every error names the file (when there is one) and says what to do. The CLI prints ``str(err)``
in one or two lines and exits with ``err.exit_code``; library users catch the class they care
about, or :class:`RawfieldError` for all of them.
"""

from __future__ import annotations

from pathlib import Path


class RawfieldError(Exception):
    """Base class. ``path`` is the file concerned (or None); ``hint`` says how to fix it."""

    exit_code = 1

    def __init__(self, message: str, *, path: str | Path | None = None, hint: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.message = message
        self.hint = hint
        text = f"{self.path}: {message}" if self.path is not None else message
        if hint:
            text += f"\n  fix: {hint}"
        super().__init__(text)


class RawDecodeError(RawfieldError):
    """The file could not be decoded as a raw image (not a raw file, truncated, corrupt)."""


class UnsupportedRawError(RawDecodeError):
    """The file is a format (or holds a CFA layout) that the toolkit cannot decode; a RawDecodeError."""


class InvalidInputError(RawfieldError, ValueError):
    """A value given to a function is outside its domain (NaN/inf, wrong shape, unknown name)."""


class UnknownMethodError(InvalidInputError, KeyError):
    """A registry lookup failed; the message lists the valid names."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return Exception.__str__(self)


class BurstError(InvalidInputError):
    """A folder is not a usable burst (empty, mixed cameras/sizes/CFAs, missing exposure data)."""


class SceneError(InvalidInputError):
    """A scene folder is broken: a raw without its JSON, a pose without a file, a file without a
    pose, mixed cameras, poses and images that disagree in number."""


class MissingExtraError(RawfieldError):
    """An optional dependency (a ``rawfield[...]`` extra) that this feature needs is not installed."""


def missing_extra(feature: str, extra: str, package: str) -> MissingExtraError:
    """The error for ``feature`` needing ``package`` from the ``extra``; the hint is the install line."""
    return MissingExtraError(f"{feature} needs the optional package {package!r}, which is not installed",
                             hint=f"pip install 'rawfield[{extra}]' (after torch==2.13.0, as in the README)")


class ImageWriteError(RawfieldError):
    """OpenImageIO could not write an image (unsupported format, disk full, bad path)."""


class ConfigError(RawfieldError):
    """A configuration file or preset is malformed."""


class CalibrationError(RawfieldError):
    """A calibration fit lacks the data it needs (too few frames, no signal, saturated)."""


class PoseEstimationError(RawfieldError):
    """Structure from motion registered too few frames."""


def unknown_method(kind: str, name: str, valid: list[str] | tuple[str, ...]) -> UnknownMethodError:
    """Build the error raised by every registry dispatcher for an unknown name."""
    return UnknownMethodError(
        f"unknown {kind} {name!r}", hint=f"use one of: {', '.join(sorted(valid))}"
    )
