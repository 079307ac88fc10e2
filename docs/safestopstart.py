"""When does ``qdd safe-stop`` send its first zero-current frame, after the process starts?

Usage: ``python docs/safestopstart.py $(date +%s.%N) [-c CONFIG]``: the shell's time before
exec is the start; the first :meth:`AkMotor.zero` call is stamped against it (stderr), and
``qdd safe-stop`` then runs as usual through the CLI (docs/benchmarks.md, issue 12)."""

from __future__ import annotations

import sys
import time
from typing import Any

START = float(sys.argv.pop(1))

from qdd_appliance.hardware import driver  # noqa: E402  (after the start is taken)

_zero = driver.AkMotor.zero
_first: list[float] = []


def _stamped(self: driver.AkMotor, *args: Any, **kwargs: Any) -> Any:
    out = _zero(self, *args, **kwargs)
    if not _first:
        _first.append(time.time() - START)
        print(f"first zero-current frame {_first[0]:.3f} s after start", file=sys.stderr)
    return out


driver.AkMotor.zero = _stamped  # type: ignore[method-assign]

from qdd_appliance.cli.main import main  # noqa: E402

sys.argv = ["qdd", "safe-stop", *sys.argv[1:]]
main()
