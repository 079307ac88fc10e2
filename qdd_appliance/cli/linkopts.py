"""What the link commands share: their options, exit codes, opening an operator, and
Ctrl-C/SIGTERM as a stop (:mod:`.link` has the commands)."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NoReturn

import click

from ..config.link import LinkConfig, Mode, Profile
from ..errors import ConfigError, LinkError, SignatureError
from ..link.session import LinkSessionError
from ..link.station.devicelink import load_signing_key
from ..link.station.operator import Operator

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"

EXIT_OK = 0
EXIT_USAGE = 2  # a bad option, endpoint, device name or signing key
EXIT_LINK = 3  # the zenoh session cannot be opened
EXIT_REFUSED = 4  # DENIED, TEMPORARILY_REJECTED, CANCELLED; a parameter set refused, or
#                   a parameter the appliance says it does not have
EXIT_FAILED = 5  # FAILED or UNSUPPORTED
EXIT_NO_ANSWER = 6  # no final ack after every retry; a device or parameter never answered

EXIT_CODES_HELP = ("Exit codes: 0 accepted (or ok), 2 usage or configuration error, 3 the "
                   "zenoh session cannot be opened, 4 refused (DENIED, TEMPORARILY_REJECTED; "
                   "a parameter set refused, an unknown parameter), 5 FAILED or UNSUPPORTED, "
                   "6 no answer (no final "
                   "ack after every retry, or the device never answered).")


@dataclass(frozen=True)
class LinkOptions:
    connect: tuple[str, ...]
    mode: Mode
    profile: Profile
    signing_key: str | None
    name: str | None
    system_id: int = 1
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    tls_verify_name: bool = True
    user: str | None = None
    password: str | None = None

    def link_config(self) -> LinkConfig:
        """The operator's session: the same TLS, login and signing settings as the
        appliance's secure config (configs/link-secure.toml) reaches."""
        return LinkConfig(enabled=True, mode=self.mode,
                          connect=self.connect or (DEFAULT_CONNECT,), profile=self.profile,
                          tls_root_ca=self.tls_root_ca, tls_cert=self.tls_cert,
                          tls_key=self.tls_key, tls_mtls=self.tls_cert is not None,
                          tls_verify_name=self.tls_verify_name, user=self.user,
                          password=self.password)


def fail(message: str, code: int) -> NoReturn:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def link_options(f: Any) -> Any:
    """The shared option group of every link command."""
    f = click.option("--password-file", type=click.Path(exists=True, dir_okay=False),
                     help="File holding the zenoh login's password (with --user); never "
                          "on the command line.")(f)
    f = click.option("--user", help="zenoh login user name (the appliance's "
                                    "link.auth_dictionary_file admits it).")(f)
    f = click.option("--tls-no-verify-name", is_flag=True,
                     help="Accept any certificate of --tls-root-ca, whatever host it names "
                          "(e.g. dialling a bare IP not in the certificate).")(f)
    f = click.option("--tls-key", type=click.Path(exists=True, dir_okay=False),
                     help="This operator's private key (PEM), with --tls-cert.")(f)
    f = click.option("--tls-cert", type=click.Path(exists=True, dir_okay=False),
                     help="This operator's certificate (PEM) for mutual TLS, signed by the "
                          "CA the appliance's link.tls_root_ca names.")(f)
    f = click.option("--tls-root-ca", type=click.Path(exists=True, dir_okay=False),
                     help="The CA (PEM) that signed the appliance's certificate: needed to "
                          "dial a tls/ endpoint.")(f)
    f = click.option("--name", "operator_name",
                     help="Operator name, for the presence token qdd/operator/NAME/presence "
                          "(default: per command).")(f)
    f = click.option("--system-id", type=click.IntRange(1, 255), default=1, show_default=True,
                     help="The appliance's MAVLink system id (its link.system_id); with "
                          "--signing-key it is part of the device's own signing key.")(f)
    f = click.option("--signing-key", type=click.Path(dir_okay=False),
                     help="MAVLink 2 signing key file (32 bytes or 64 hex digits): the "
                          "shared secret; each device signs with a key of its own derived "
                          "from it, its name and its system id.")(f)
    f = click.option("--profile", type=click.Choice(["normal", "high-latency"]),
                     default="normal", show_default=True, help="zenoh timeouts and lease.")(f)
    f = click.option("--mode", type=click.Choice(["peer", "client"]), default="peer",
                     show_default=True, help="zenoh session mode.")(f)
    return click.option("--connect", multiple=True, metavar="ENDPOINT",
                        help=f"zenoh endpoint to connect to (repeatable; default "
                             f"{DEFAULT_CONNECT}).")(f)


def options(kw: dict[str, Any]) -> LinkOptions:
    mode: Mode = kw.pop("mode")
    profile: Profile = kw.pop("profile")
    password_file = kw.pop("password_file")
    password = None
    if password_file is not None:
        with open(password_file, encoding="utf-8") as fh:
            password = fh.read().strip()
    return LinkOptions(tuple(kw.pop("connect")), mode, profile,
                       kw.pop("signing_key"), kw.pop("operator_name"), kw.pop("system_id"),
                       tls_root_ca=kw.pop("tls_root_ca"), tls_cert=kw.pop("tls_cert"),
                       tls_key=kw.pop("tls_key"),
                       tls_verify_name=not kw.pop("tls_no_verify_name"),
                       user=kw.pop("user"), password=password)


def open_operator(opts: LinkOptions, *, passive: bool, name: str = "") -> Operator:
    """An operator for ``opts``, or exit 2 (bad settings) or 3 (no session).

    Each invocation signs on a random link id (1..255): two processes with the same
    MAVLink ids then sign separate streams, so neither's frames look replayed.
    """
    try:
        signing = None if opts.signing_key is None else \
            load_signing_key(opts.signing_key, link_id=random.randint(1, 255))
        return Operator(opts.link_config(), name=opts.name or name or f"qdd-{os.getpid()}",
                        signing=signing, passive=passive, device_system_id=opts.system_id)
    except LinkSessionError as exc:
        fail(str(exc), EXIT_LINK)
    except (ConfigError, SignatureError) as exc:
        fail(str(exc), EXIT_USAGE)
    except LinkError as exc:
        fail(str(exc), EXIT_LINK)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event that Ctrl-C or SIGTERM sets, while inside; the old handlers come back."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT,
                                                                      signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


__all__ = ["DEFAULT_CONNECT", "EXIT_CODES_HELP", "EXIT_FAILED", "EXIT_LINK", "EXIT_NO_ANSWER",
           "EXIT_OK", "EXIT_REFUSED", "EXIT_USAGE", "LinkOptions", "fail", "link_options",
           "open_operator", "options", "stop_on_signals"]
