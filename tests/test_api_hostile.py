"""Hostile input against the API: bodies JSON cannot echo, oversized bodies, slow and idle
connections. Every answer is a clean 4xx; none is a 5xx."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.api import PIN, auth, make_client
from tests.support.served import served

HOSTILE = [
    b'{"pin": NaN}',
    b'{"pin": Infinity}',
    b'{"pin": -Infinity}',
    b"[1e999]",
    b'{"pin": 1e999}',
    b'{"pin": "\\ud800"}',
    b'{"pin": "\\udfff\\ud800x"}',
    b'{"\\ud800": 1}',
    b'{"pin": "1", "\\ud800": NaN}',
    b"\xff\xfe\x00",
    b"[" * 3000,
    b'{"pin": {"pin": [NaN, "\\ud800"]}}',
    b"",
    b"null",
]


@pytest.fixture
def client() -> Iterator[TestClient]:
    loop = ScriptedLoop(lumped_like_spec())
    with make_client(loop) as c:
        yield c


def plain_json(text: str) -> object:
    """The answer parses as strict JSON (no NaN, no lone surrogate)."""

    def refuse(value: str) -> object:
        raise AssertionError(f"non-standard JSON constant {value}")

    data = json.loads(text, parse_constant=refuse)
    text.encode("utf-8")
    return data


@pytest.mark.parametrize("body", HOSTILE)
def test_a_login_body_json_cannot_echo_is_a_clean_4xx(client: TestClient, body: bytes) -> None:
    r = client.post("/api/login", content=body, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500, r.text
    data = plain_json(r.text)
    assert "token" not in r.text and isinstance(data, dict)
    assert "NaN" not in r.text and "Infinity" not in r.text  # the input is not echoed
    assert "\\ud800" not in r.text and "input" not in r.text


@pytest.mark.parametrize(
    "body",
    [
        b'{"drop_height": NaN}',
        b'{"reference_height": Infinity}',
        b'{"x_target": 1e999}',
        b'{"x_target": -1e999}',
        b'{"mode": "\\ud800"}',
        b'{"\\udc00": 0.5}',
        b'{"reference_height": "0.5\\ud800"}',
    ],
)
def test_settings_body_json_cannot_echo_is_422_and_changes_nothing(
    client: TestClient, body: bytes
) -> None:
    h = auth(client) | {"content-type": "application/json"}
    before = client.get("/api/settings").json()
    r = client.put("/api/settings", content=body, headers=h)
    assert r.status_code == 422, r.text
    detail = plain_json(r.text)["detail"]  # type: ignore[index]
    assert all(set(d) == {"loc", "msg", "type"} for d in detail)
    assert client.get("/api/settings").json() == before


def test_a_nan_reference_names_finiteness_not_a_range(client: TestClient) -> None:
    h = auth(client) | {"content-type": "application/json"}
    r = client.put("/api/settings", content=b'{"reference_height": NaN}', headers=h)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "reference_height"]
    assert "finite" in r.json()["detail"][0]["msg"]


def test_a_body_over_the_limit_is_413_whether_its_length_is_given_or_not(
    client: TestClient,
) -> None:
    big = b'{"pin": "' + b"1" * 5000 + b'"}'
    r = client.post("/api/login", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "4096 bytes" in r.json()["detail"]
    assert r.headers["connection"] == "close"

    def chunks() -> Iterator[bytes]:
        yield b'{"pin": "'
        for _ in range(50):
            yield b"1" * 100
        yield b'"}'

    r = client.post("/api/login", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    r = client.post("/api/login", content=b'{"pin": "000000"}', headers={"content-length": "x"})
    assert r.status_code == 400
    # a chunked body under the limit reaches the route as it was sent
    r = client.post(
        "/api/login",
        content=iter([b'{"pin": ', f'"{PIN}"}}'.encode()]),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 200 and r.json()["token"]


def test_a_huge_body_is_refused_by_its_length_before_it_is_sent() -> None:
    """Over a real socket: the 413 comes back while the client has sent only the headers
    of a 20 MB body, and the server closes the connection."""
    with served() as server, socket.create_connection((server.host, server.port), 10) as s:
        s.sendall(
            b"POST /api/login HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n"
            b"content-length: 20000000\r\n\r\n" + b"{" * 1000
        )
        answer = b""
        while chunk := s.recv(65536):
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 413 ")
    assert b"connection: close" in answer.lower()
