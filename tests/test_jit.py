"""Where the compiled kernels' cache lives (qdd_appliance/jit.py): never the package's
directory, which may be read-only."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from qdd_appliance import jit


def test_the_cache_dir_is_the_services_then_the_users(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("CACHE_DIRECTORY", str(tmp_path / "svc"))
    assert jit.cache_dir() == tmp_path / "svc" / "numba"
    monkeypatch.delenv("CACHE_DIRECTORY")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.cache_dir() == tmp_path / "xdg" / "qdd-appliance" / "numba"
    assert (tmp_path / "xdg" / "qdd-appliance" / "numba").is_dir()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "set"))
    assert jit.cache_dir() == tmp_path / "set"


def test_a_cache_home_that_cannot_hold_it_falls_back_to_a_temporary_dir(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    blocked = tmp_path / "a-file"  # not a directory: nothing can be made under it, as root
    blocked.write_text("")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("CACHE_DIRECTORY", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    d = jit.cache_dir()
    assert blocked not in d.parents and d.is_dir() and os.access(d, os.W_OK)


def test_a_shared_temporary_dir_that_others_can_write_is_not_used(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The temporary fallback's name can be guessed: made world-writable (as another user
    could have made it), it is refused for a fresh private directory."""
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("CACHE_DIRECTORY", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    shared = tmp_path / "shared"
    shared.mkdir()
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(shared))
    guessed = shared / f"qdd-appliance-numba-{os.getuid()}"
    guessed.mkdir(mode=0o777)
    guessed.chmod(0o777)
    d = jit.cache_dir()
    assert d != guessed and d.is_dir() and not d.stat().st_mode & 0o077
    guessed.chmod(0o700)  # private and ours: used
    assert jit.cache_dir() == guessed


def test_the_package_dir_is_not_the_cache() -> None:
    pkg = Path(jit.__file__).resolve().parent
    assert pkg not in Path(os.environ["NUMBA_CACHE_DIR"]).resolve().parents


def test_the_kernels_are_compiled_at_import_and_never_again() -> None:
    # declared signatures: one compiled version each, loaded with the module; a call with
    # other array types raises instead of compiling (in a tick, that would be seconds)
    import numpy as np

    from qdd_appliance.estimation import kernels
    from qdd_appliance.plant import fastkernel

    names = [*kernels.__all__, "substeps", "contact", "frame"]
    for name in names:
        k = getattr(kernels, name, None) or getattr(fastkernel, name)
        assert len(k.signatures) == 1, name
    g32 = np.zeros((6, 11), dtype=np.float32)
    with pytest.raises(TypeError):
        kernels.matvec(g32, np.zeros(11), np.zeros(6))
    assert len(kernels.matvec.signatures) == 1
