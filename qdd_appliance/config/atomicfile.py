"""Small files written atomically: a temporary file in the same directory, fsync,
``os.replace``, fsync of the directory, so a crash leaves the old file or the new
one, never half of one. The link's parameter store and replay state use it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def temporaries(path: Path) -> list[Path]:
    """Temporary files an interrupted :func:`write_atomically` of ``path`` left."""
    try:
        return sorted(path.parent.glob(f".{path.name}.*.tmp"))
    except OSError:
        return []


def write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` (UTF-8, mode 0644); OSError if it cannot be
    written, and then ``path`` is unchanged."""
    directory = path.parent
    for stale in temporaries(path):
        with contextlib.suppress(OSError):
            stale.unlink()
    tmp = ""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fchmod(f.fileno(), 0o644)
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = ""
        _fsync_dir(directory)
    finally:
        if tmp:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


__all__ = ["temporaries", "write_atomically"]
