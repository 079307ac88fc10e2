"""The appliance's configuration: one typed, frozen, validated object.

It is built in one place from three layers, each overriding the one before: a
TOML file, environment variables ``QDD_<SECTION>_<KEY>=value`` (``QDD_CONTROL_FORCE_N=7.5``,
``QDD_SIM_PLANT_SURFACE_M=0.03``) and the CLI's ``--set section.key=value``.
Override text is typed by the schema. Unknown keys are errors. Every problem is
collected, not just the first, and each names where it is: the file and the
dotted key, or the environment variable, or ``--set``.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..safety.limits import FORCE_LIMIT_CEILING_N, looser
from .layered import Override, env_overrides, set_overrides
from .schema import GAIN_BOUNDS, AppConfig
from .sections import collect
from .tomlread import load_toml


class ConfigProblems(ConfigError):
    """Several configuration problems at once; ``problems`` holds each, in order."""

    def __init__(self, problems: Sequence[ConfigError]) -> None:
        if not problems:
            raise ValueError("ConfigProblems needs at least one problem")
        self.problems = tuple(problems)
        lines = [str(p) for p in self.problems]
        text = lines[0] if len(lines) == 1 else (
            f"{len(lines)} configuration problems:\n  " + "\n  ".join(lines))
        super().__init__(text)
        self.source, self.key = problems[0].source, problems[0].key


def find_config(path: str | Path) -> Path:
    """``path`` as given if it exists, else the shipped config of that name
    (``configs/sim.toml`` works from any directory)."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    for root in (Path(__file__).resolve().parents[2],
                 Path(sys.prefix) / "share" / "qdd-appliance"):
        candidate = root / p
        if candidate.exists():
            return candidate
    return p


def load_config(path: str | Path, *, env: Mapping[str, str] | None = None,
                overrides: Sequence[str | Override] = ()) -> AppConfig:
    """The file at ``path``, then ``QDD_*`` variables of ``env`` (default: the process
    environment), then ``overrides`` (``section.key=value``). Raises ConfigError
    (:class:`ConfigProblems` when there are several) naming every problem."""
    cfg, problems = collect_config(path, env=env, overrides=overrides)
    if problems:
        raise ConfigProblems(problems)
    return cfg


PERSISTED = "persisted"


def with_persisted(path: str | Path, *, env: Mapping[str, str] | None = None,
                   overrides: Sequence[str | Override] = (),
                   say: Callable[[str], None] = lambda _: None) -> AppConfig:
    """:func:`load_config`, then the link's persisted parameters (``link.params_path``)
    layered between the file and the environment. A persisted value that is now
    refused (the bounds changed, a key was renamed) is dropped and reported through
    ``say``, not fatal: the device must start."""
    cfg = load_config(path, env=env, overrides=overrides)
    store_path = cfg.link.service.params_path
    if not store_path:
        return cfg
    from .persisted import ParamStore

    store = ParamStore(store_path)
    pairs = store.load()
    for problem in store.problems:
        say(f"parameter store: {problem}")
    origin = f"{PERSISTED} {store_path}"
    kept = [Override(key, text, origin) for key, text in _not_looser(cfg, pairs, say)]
    while kept:
        cfg2, problems = collect_config(path, env=env, overrides=overrides, persisted=kept)
        bad = {pr.key for pr in problems if pr.source == origin}
        if not problems:
            return cfg2
        if not bad:  # the persisted values are fine; something else is wrong
            raise ConfigProblems(problems)
        for pr in problems:
            if pr.source == origin:
                say(f"parameter store: dropped {pr}")
        kept = [o for o in kept if o.key not in bad]
    return cfg


def _not_looser(cfg: AppConfig, pairs: Sequence[tuple[str, str]],
                say: Callable[[str], None]) -> list[tuple[str, str]]:
    """The persisted pairs less every safety threshold set looser than the config file
    has it: a loosening over the link lasts until the restart (issue 15)."""
    out = []
    for key, text in pairs:
        section, _, name = key.partition(".")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        file_value = getattr(cfg.safety, name, None) if section == "safety" else None
        if isinstance(file_value, int | float) and looser(name, value, float(file_value)):
            say(f"parameter store: reverted {key} = {text} to the config file's "
                f"{file_value:g} (a loosening set over the link lasts until restart)")
            continue
        out.append((key, text))
    return out


def check_config(path: str | Path, *, env: Mapping[str, str] | None = None,
                 overrides: Sequence[str | Override] = ()) -> list[ConfigError]:
    """Every problem with a configuration (empty: it is good)."""
    try:
        return collect_config(path, env=env, overrides=overrides)[1]
    except ConfigError as exc:  # the file itself is missing or not TOML
        return [exc]


def collect_config(path: str | Path, *, env: Mapping[str, str] | None = None,
                   overrides: Sequence[str | Override] = (),
                   persisted: Sequence[Override] = ()
                   ) -> tuple[AppConfig, list[ConfigError]]:
    """The configuration and every problem found. Where a value is wrong its default
    stands in, so the config is usable for best-effort work (``qdd safe-stop``)
    when the problems lie elsewhere. A missing or malformed file raises.

    ``overrides`` are ``section.key=value`` strings (``--set``) or ready
    :class:`~qdd_appliance.config.layered.Override` values (``--force``); they win over ``env``.
    ``persisted`` (parameters an operator set over the link, kept across reboots) sit
    between the file and ``env``.
    """
    p = find_config(path)
    data = load_toml(p)
    layered = env_overrides(os.environ if env is None else env)
    ready = [o for o in overrides if isinstance(o, Override)]
    sets, errors = set_overrides(o for o in overrides if isinstance(o, str))
    return collect(data, source=str(p), overrides=[*persisted, *layered, *sets, *ready],
                    errors=errors)


def parse_config(data: dict[str, Any], *, source: str,
                 overrides: Sequence[Override] = ()) -> AppConfig:
    """Parse TOML data (with optional overrides); raise naming every problem."""
    cfg, problems = collect(data, source=source, overrides=overrides)
    if problems:
        raise ConfigProblems(problems)
    return cfg


def check_profile_fit(cfg: AppConfig, peak_current_a: float) -> None:
    """Cross-checks that need the loaded firmware profile."""
    if cfg.control.max_current_a > peak_current_a:
        raise ConfigError(f"must not exceed the profile's peak current {peak_current_a:g} A",
                          source=cfg.source, key="control.max_current_a")


__all__ = ["FORCE_LIMIT_CEILING_N", "GAIN_BOUNDS", "AppConfig", "ConfigError", "ConfigProblems",
           "check_config", "check_profile_fit", "collect_config", "find_config", "load_config",
           "parse_config", "with_persisted"]
