"""HTTPS for the booth: ``tflex cert`` makes a booth CA and a station certificate signed
by it; ``tflex serve --tls-cert/--tls-key`` serves over uvicorn's TLS with a Secure
session cookie."""

from __future__ import annotations

import json
import shutil
import ssl
import subprocess
import urllib.request
from pathlib import Path

import pytest
from pydantic import ValidationError

from app.api.tls import make_booth_cert
from app.cli import build_parser, main
from app.station.settings import StationSettings
from tests.support.served import PIN, served

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl")


def text_of(cert: Path) -> str:
    done = subprocess.run(
        ["openssl", "x509", "-in", str(cert), "-noout", "-text"],
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout


def test_the_booth_cert_is_signed_by_the_booth_ca_for_its_names(tmp_path: Path) -> None:
    made = make_booth_cert(tmp_path, ["booth-pc", "10.20.30.40"])
    assert made.ca_made
    assert made.names == ("booth-pc", "10.20.30.40", "localhost", "127.0.0.1", "::1")
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", str(made.ca), str(made.cert)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr
    text = text_of(made.cert)
    assert "DNS:booth-pc" in text and "IP Address:10.20.30.40" in text
    assert "IP Address:127.0.0.1" in text and "TLS Web Server Authentication" in text
    assert "CA:FALSE" in text and "CA:TRUE" in text_of(made.ca)
    for key in (made.key, tmp_path / "booth-ca.key"):
        assert key.stat().st_mode & 0o777 == 0o600
    ca_before = made.ca.read_bytes()
    again = make_booth_cert(tmp_path, ["booth-pc.local"])  # a new address: same CA
    assert not again.ca_made and again.ca.read_bytes() == ca_before
    assert "DNS:booth-pc.local" in text_of(again.cert)


def test_tflex_cert_prints_how_to_serve(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cert", "--dir", str(tmp_path / "tls"), "--name", "booth-pc"]) == 0
    out = capsys.readouterr().out
    assert "booth-ca.pem" in out and "tflex serve --tls-cert" in out
    args = build_parser().parse_args(["serve", "--tls-cert", "c.pem", "--tls-key", "k.pem"])
    assert (args.tls_cert, args.tls_key) == ("c.pem", "k.pem")


def test_the_station_serves_https_with_a_secure_cookie(tmp_path: Path) -> None:
    made = make_booth_cert(tmp_path, ["booth-pc"])
    trust = ssl.create_default_context(cafile=str(made.ca))
    with served(tls_cert=str(made.cert), tls_key=str(made.key)) as st:
        base = f"https://127.0.0.1:{st.port}"
        with urllib.request.urlopen(f"{base}/api/status", context=trust, timeout=10) as r:
            assert json.loads(r.read())["state"] == "idle"
            assert r.headers["content-security-policy"]
        req = urllib.request.Request(
            f"{base}/api/login",
            data=json.dumps({"pin": PIN}).encode(),
            headers={"content-type": "application/json"},
        )
        with urllib.request.urlopen(req, context=trust, timeout=10) as r:
            cookie = r.headers["set-cookie"]
        assert "Secure" in cookie and "HttpOnly" in cookie
        with pytest.raises(OSError):  # plain HTTP is not served on the TLS port
            urllib.request.urlopen(f"http://127.0.0.1:{st.port}/api/status", timeout=10).read()


def test_settings_want_both_tls_files_and_existing_ones(tmp_path: Path) -> None:
    made = make_booth_cert(tmp_path, ["booth-pc"])
    with pytest.raises(ValidationError, match="together"):
        StationSettings.without_env_file(tls_cert=str(made.cert))
    with pytest.raises(ValidationError, match="no such file"):
        StationSettings.without_env_file(tls_cert=str(tmp_path / "none.pem"), tls_key=str(made.key))
    s = StationSettings.without_env_file(tls_cert=str(made.cert), tls_key=str(made.key))
    assert s.tls_cert == str(made.cert)
