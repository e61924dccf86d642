"""The booth's own certificate for HTTPS (``tflex cert``), made with the system's openssl.

The booth has no public name, so no public authority can sign for it. ``make_booth_cert``
makes a small certificate authority of the booth's own (``booth-ca.pem``, kept with its
key and reused on the next run) and, signed by it, the station's certificate
(``station.pem``, ``station.key``) for the booth PC's names and addresses. The tablet
and the kiosk browser trust ``booth-ca.pem`` once (deploy/booth-checklist.md); a new
station certificate (another address, a renewal) needs no new trust.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

CA_DAYS = 3650
CERT_DAYS = 397
"""Browsers refuse server certificates valid for longer than 398 days."""
CA_NAME = "T-Flex booth CA"
LOOPBACK = ("localhost", "127.0.0.1", "::1")


class CertError(Exception):
    """openssl is missing or failed; the message says why."""


@dataclass(frozen=True)
class BoothCert:
    ca: Path
    cert: Path
    key: Path
    names: tuple[str, ...]
    ca_made: bool


def default_names() -> list[str]:
    """The booth PC's host name (and its ``.local`` name), localhost, the loopback
    addresses and the address of the interface that routes outwards."""
    host = socket.gethostname()
    names = [host, f"{host}.local", "localhost", "127.0.0.1", "::1"]
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent: only the route is looked up
            names.append(s.getsockname()[0])
    except OSError:
        pass
    return list(dict.fromkeys(names))


def _san(names: list[str]) -> str:
    parts = []
    for name in names:
        try:
            parts.append(f"IP:{ipaddress.ip_address(name)}")
        except ValueError:
            parts.append(f"DNS:{name}")
    return ",".join(parts)


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("openssl is not installed (Debian: apt install openssl)")
    done = subprocess.run([exe, *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {done.stderr.strip()[-400:]}")


def _new_key(path: Path) -> None:
    """A P-256 key, readable by its owner only from the start."""
    os.close(os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600))
    os.chmod(path, 0o600)
    curve = "ec_paramgen_curve:P-256"
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", curve, "-out", str(path))


def make_booth_cert(directory: Path, names: list[str] | None = None) -> BoothCert:
    """The booth CA (made unless ``directory`` has one) and a new station certificate
    for ``names`` (default :func:`default_names`; the loopback names always, for the
    kiosk on the booth PC) in ``directory``."""
    names = list(dict.fromkeys([*(names or default_names()), *LOOPBACK]))
    if not names:
        raise CertError("the certificate needs at least one name or address")
    directory.mkdir(parents=True, exist_ok=True)
    ca, ca_key = directory / "booth-ca.pem", directory / "booth-ca.key"
    cert, key = directory / "station.pem", directory / "station.key"
    ca_made = not (ca.exists() and ca_key.exists())
    if ca_made:
        _new_key(ca_key)
        _openssl(
            "req", "-x509", "-new", "-key", str(ca_key), "-out", str(ca),
            "-days", str(CA_DAYS), "-subj", f"/CN={CA_NAME}",
            "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        )  # fmt: skip
    _new_key(key)
    with tempfile.TemporaryDirectory() as tmp:
        csr, ext = Path(tmp) / "station.csr", Path(tmp) / "ext.cnf"
        ext.write_text(
            "basicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature\n"
            "extendedKeyUsage=serverAuth\n"
            f"subjectAltName={_san(names)}\n"
        )
        _openssl("req", "-new", "-key", str(key), "-out", str(csr), "-subj", f"/CN={names[0]}")
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
            "-out", str(cert), "-days", str(CERT_DAYS), "-sha256",
            "-set_serial", f"0x{secrets.token_hex(16)}", "-extfile", str(ext),
        )  # fmt: skip
    return BoothCert(ca, cert, key, tuple(names), ca_made)
