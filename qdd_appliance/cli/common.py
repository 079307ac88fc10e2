"""What the ``qdd`` commands share: the config options, loading, failing, signals.

Imported by :mod:`.main` and :mod:`.bench` (which do not import each other)."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any, NoReturn

import click

from ..app.exitcodes import exit_code
from ..config.app import AppConfig, with_persisted
from ..config.layered import Override
from ..errors import QddError
from ..protocol.profiles import FirmwareProfile, load_profile

DEFAULT_CONFIG = "configs/sim.toml"
EXIT_CODES_HELP = ("Exit codes: 0 ok, 1 FAULT (an interlock, a failed self-test, an "
                   "emergency stop), 2 configuration or usage error, 3 bus error (CAN bus or "
                   "FT300 serial port). qdd cmd and qdd param: see their own help.")


def fail(exc: QddError, code: int | None = None) -> NoReturn:
    click.echo(f"error: {exc}", err=True)
    sys.exit(exit_code(exc) if code is None else code)


def say(text: str) -> None:
    click.echo(text, err=True)


def config_options(f: Any) -> Any:
    """The shared option group: ``--config`` and the repeatable ``--set``."""
    f = click.option("--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE",
                     help="Override one config value (repeatable); wins over QDD_* "
                          "environment variables, which win over the file.")(f)
    return click.option("--config", "-c", "config_path", default=DEFAULT_CONFIG,
                        show_default=True, type=click.Path(dir_okay=False),
                        help="Appliance configuration (TOML).")(f)


def load(config_path: str, sets: Sequence[str], extra: Sequence[Override] = ()
          ) -> tuple[AppConfig, FirmwareProfile]:
    """The layered configuration and its firmware profile, or exit 2 naming every problem."""
    try:
        cfg = with_persisted(config_path, overrides=[*sets, *extra], say=say)
        return cfg, load_profile(cfg.motor.profile)
    except QddError as exc:
        fail(exc)


def parse_targets(text: str) -> tuple[float, ...]:
    """``--targets``: positive newtons, comma-separated (bench force, rig protocol)."""
    try:
        levels = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        levels = ()
    if not levels or not all(0.0 < v <= 20.0 for v in levels):
        raise click.BadParameter(f"{text!r}: comma-separated forces in N, each in (0, 20]",
                                 param_hint="--targets")
    return levels


def stop_on_signals() -> threading.Event:
    """Ctrl-C and systemd's SIGTERM set the event: every run ends at zero current."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


__all__ = ["DEFAULT_CONFIG", "EXIT_CODES_HELP", "config_options", "fail", "load",
           "parse_targets", "say", "stop_on_signals"]
