"""Atomic file writes: write to a temporary file beside the target, then rename over it."""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path in ``path``'s folder; on success it replaces ``path`` (with the usual
    permissions), on error it is removed — a reader never sees a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{suffix}", dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


_OUR_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]+\.tmp(\.[A-Za-z0-9]+)?$")


def sweep_temporaries(folder: str | Path, older_than: float = 300.0) -> list[Path]:
    """Remove the temporaries :func:`atomic_path` left in ``folder`` when a process was killed
    mid-write (``.<stem>.<random>.tmp<.ext>``, older than ``older_than`` seconds so a concurrent
    writer's live file is kept). Other files are never touched. Returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed, now = [], time.time()
    for p in folder.iterdir():
        if p.is_file() and _OUR_TEMPORARY.match(p.name) and now - p.stat().st_mtime > older_than:
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed
