"""numba for the compiled kernels (estimation/kernels.py, plant/fastkernel.py): its
on-disk cache's place (set before numba is first imported), the kernels' argument types,
and their decorator.

Every kernel declares its argument types, so it is compiled (or loaded from the cache) when
its module is imported, before any loop runs, and never in a tick; a call with other array
types raises. A read-only array parameter takes a writeable array too; an int or a bool
parameter a float. Import this module only where a kernel runs: the lean commands
(``qdd safe-stop``, ``qdd config check``) never load numba.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np

_ENV = "NUMBA_CACHE_DIR"


def cache_dir() -> Path:
    """Where the compiled kernels are cached: ``$NUMBA_CACHE_DIR`` if set, else the
    service's cache directory (systemd's ``$CACHE_DIRECTORY``), else
    ``$XDG_CACHE_HOME`` or ``~/.cache``, under ``qdd-appliance/numba``; a temporary
    directory when none of these can be written (the package's own directory may be
    read-only, and is never used)."""
    if os.environ.get(_ENV):
        return Path(os.environ[_ENV])
    service = os.environ.get("CACHE_DIRECTORY", "").split(":")[0]
    tmp = Path(tempfile.gettempdir()) / f"qdd-appliance-numba-{os.getuid()}"
    try:
        base = Path(service) if service else (
            Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "qdd-appliance")
    except RuntimeError:  # no home directory known (no $HOME, no passwd entry)
        base = tmp.parent
    for d in (base / "numba", tmp):
        try:
            d.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d, os.W_OK) and (d != tmp or _private(d)):
            return d
    return Path(tempfile.mkdtemp(prefix="qdd-numba-"))


def _private(d: Path) -> bool:
    """``d`` (in the shared temporary directory, at a name anyone can guess) is ours and
    writable by nobody else: the cache holds machine code that the appliance loads, so a
    directory another user made or can write would let them run code in it."""
    st = d.lstat()
    return not d.is_symlink() and st.st_uid == os.getuid() and not st.st_mode & 0o022


os.environ[_ENV] = str(cache_dir())  # read by numba when it is first imported, just below
from numba import njit, types  # noqa: E402

R1, R2 = (types.Array(types.float64, d, "C", readonly=True) for d in (1, 2))
W1, W2 = types.float64[::1], types.float64[:, ::1]
F, N, B = types.float64, types.intp, types.boolean
F2 = types.UniTuple(F, 2)  # type: ignore[no-untyped-call]
F4 = types.UniTuple(F, 4)  # type: ignore[no-untyped-call]
N2 = types.UniTuple(N, 2)  # type: ignore[no-untyped-call]
VOID = types.void

_K = TypeVar("_K", bound=Callable[..., Any])
A = np.ndarray  # the kernels' array arguments (float64, C-contiguous: the types above)


def kernel(signature: Any) -> Callable[[_K], _K]:
    """The kernel decorator for a signature (``cache=True``: the machine code on disk)."""
    return cast(Callable[[_K], _K], njit(signature, cache=True, nogil=True))


__all__ = [
    "F2",
    "F4",
    "N2",
    "R1",
    "R2",
    "VOID",
    "W1",
    "W2",
    "A",
    "B",
    "F",
    "N",
    "cache_dir",
    "kernel",
]
