"""Throwaway X.509 certificates for the link's TLS / mTLS tests, made with the openssl CLI.

:func:`make_ca` writes a self-signed CA into a directory, :func:`make_leaf` a
certificate that CA signs (EC P-256, valid one day, no passphrase). A leaf carries
both ``serverAuth`` and ``clientAuth``, so one certificate serves a listener and a
connector, and a subjectAltName of ``IP:127.0.0.1, DNS:localhost``, so zenoh's name
check passes on loopback. The ``cryptography`` package is not a dependency of this project, so
this shells out to ``openssl`` (OpenSSL 1.1.1 or newer: ``-addext``);
:data:`OPENSSL` is None where it is missing, and the tests skip.

Usage::

    ca = make_ca(tmp_path, "test-ca")
    server = make_leaf(tmp_path, ca, "appliance")
    LinkConfig(listen=(...,), tls_root_ca=ca.cert, tls_cert=server.cert,
               tls_key=server.key)
"""

from __future__ import annotations

import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

OPENSSL = shutil.which("openssl")
LOOPBACK_SAN = "IP:127.0.0.1,DNS:localhost"


@dataclass(frozen=True)
class Pem:
    """A certificate and its private key, as file paths (PEM)."""

    name: str
    cert: str
    key: str


def _openssl(*args: str) -> None:
    if OPENSSL is None:
        raise RuntimeError("openssl is not installed")
    done = subprocess.run([OPENSSL, *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {done.stderr.strip()}")


_EC = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")


def make_ca(directory: Path, name: str) -> Pem:
    """A self-signed CA ``<name>.pem`` / ``<name>.key`` with common name ``name``."""
    cert, key = directory / f"{name}.pem", directory / f"{name}.key"
    _openssl("req", "-x509", *_EC, "-keyout", str(key), "-out", str(cert),
             "-subj", f"/CN={name}", "-days", "1", "-set_serial", _serial(),
             "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    return Pem(name, str(cert), str(key))


def make_leaf(directory: Path, ca: Pem, name: str, *, san: str = LOOPBACK_SAN) -> Pem:
    """A certificate for common name ``name`` signed by ``ca`` (server and client use)."""
    cert, key = directory / f"{name}.pem", directory / f"{name}.key"
    csr, ext = directory / f"{name}.csr", directory / f"{name}.ext"
    ext.write_text("basicConstraints=critical,CA:FALSE\n"
                   "keyUsage=critical,digitalSignature,keyEncipherment\n"
                   "extendedKeyUsage=serverAuth,clientAuth\n"
                   f"subjectAltName={san}\n")
    _openssl("req", "-new", *_EC, "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}")
    _openssl("x509", "-req", "-in", str(csr), "-CA", ca.cert, "-CAkey", ca.key,
             "-set_serial", _serial(), "-days", "1", "-sha256", "-extfile", str(ext),
             "-out", str(cert))
    return Pem(name, str(cert), str(key))


def _serial() -> str:
    return "0x" + secrets.token_hex(16)
