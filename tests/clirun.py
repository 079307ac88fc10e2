"""``qdd`` in this process, through click's CliRunner: for the CLI tests where a separate
process is not the point (signals, systemd and start-up time keep their subprocesses).

It returns what ``subprocess.run`` would (``returncode``, ``stdout``, ``stderr``), runs in
the repository root as the subprocess tests did, and puts back the SIGINT and SIGTERM
handlers the commands install (``stop_on_signals``)."""

from __future__ import annotations

import contextlib
import os
import signal
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from click.testing import CliRunner

from qdd_appliance.cli.main import main

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Ran:
    returncode: int
    stdout: str
    stderr: str


@contextlib.contextmanager
def _in_root() -> Iterator[None]:
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        yield
    finally:
        os.chdir(cwd)
        for s, h in handlers.items():
            signal.signal(s, h)


def qdd(*args: str, env: dict[str, str] | None = None) -> Ran:
    """``qdd ARGS`` in-process; an exception other than SystemExit is a traceback on
    stderr and exit 1, as the interpreter would give."""
    with _in_root():
        r = CliRunner().invoke(main, list(args), env=env, prog_name="qdd")
    stderr = r.stderr
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        assert r.exc_info is not None
        stderr += "".join(traceback.format_exception(*r.exc_info))
    return Ran(r.exit_code, r.stdout, stderr)


__all__ = ["ROOT", "Ran", "qdd"]
