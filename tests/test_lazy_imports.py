"""Commands that need little load little: ``qdd config check`` and ``qdd status --help``
never import numpy, numba or zenoh (nor the MAVLink dialect), checked in a fresh interpreter
because the test process itself has them all loaded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numpy", "numba", "scipy", "zenoh", "pymavlink", "matplotlib",
         "qdd_appliance.link.dialect.qdd")

PROBE = """
import json, sys
from qdd_appliance.cli.main import main
try:
    main(sys.argv[1:], prog_name="qdd")
except SystemExit as exc:
    code = exc.code
else:
    code = 0
print(json.dumps({"code": code, "loaded": [m for m in HEAVY if m in sys.modules]}),
      file=sys.stderr)
""".replace("HEAVY", repr(HEAVY))


def _loaded_by(*args: str) -> list[str]:
    done = subprocess.run([sys.executable, "-c", PROBE, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, check=False)
    report = json.loads(done.stderr.strip().splitlines()[-1])
    assert report["code"] in (0, None), done.stderr
    return list(report["loaded"])


@pytest.mark.parametrize("args", [("config", "check", "configs/sim.toml"),
                                  ("status", "--help"), ("safe-stop", "--help"),
                                  # the sim's plant answers in-process: its Python fast loop
                                  ("safe-stop", "-c", "configs/sim.toml")])
def test_lean_commands_load_neither_numpy_nor_zenoh(args: tuple[str, ...]) -> None:
    assert _loaded_by(*args) == []
