"""Fuzzing the API over its own OpenAPI schema (hypothesis, derandomized so that CI runs
the same cases every time): every operation the schema lists, with bodies built from
its request schema, with mutated ones (wrong types, extra keys, NaN, Infinity, 1e999,
lone surrogates, deep nesting) and with raw bytes, logged in and not, gets an answer
below 500 whose body is strict JSON. Raw HTTP garbage sent to a real server gets no 5xx
either."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.api import PIN, make_client
from tests.support.served import served

FUZZ = settings(
    derandomize=True,
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
END = b"\r\n\r\n"
HOSTILE_TEXT = ["NaN", "-Infinity", "Infinity", "1e999", "-1e999", '"\\ud800"', '"\\udfff"']


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    with make_client(ScriptedLoop(lumped_like_spec()), login_max_failures=10**6) as c:
        yield c


@pytest.fixture(scope="module")
def schema(client: TestClient) -> dict[str, Any]:
    out: dict[str, Any] = client.get("/openapi.json").json()
    return out


def operations(schema: dict[str, Any]) -> list[tuple[str, str, dict[str, Any] | None]]:
    """(method, path, JSON body schema or None) of every operation."""
    ops = []
    for path, methods in schema["paths"].items():
        for method, op in methods.items():
            body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
            ops.append((method.upper(), path, body.get("schema")))
    return ops


def resolve(node: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in node:
        name = node["$ref"].rsplit("/", 1)[-1]
        node = schema["components"]["schemas"][name]
    return node


def from_schema(node: dict[str, Any], schema: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values the schema describes (the shapes a client is told to send)."""
    node = resolve(node, schema)
    if "anyOf" in node:
        return st.one_of([from_schema(n, schema) for n in node["anyOf"]])
    if "enum" in node:
        return st.sampled_from(node["enum"])
    kind = node.get("type")
    if kind == "object":
        props = {k: from_schema(v, schema) for k, v in node.get("properties", {}).items()}
        return st.fixed_dictionaries({}, optional=props)
    if kind == "string":
        lo, hi = node.get("minLength", 0), node.get("maxLength", 40)
        return st.text(min_size=lo, max_size=hi)
    if kind in ("number", "integer"):
        return st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers())
    if kind == "boolean":
        return st.booleans()
    if kind == "null":
        return st.none()
    return json_values


json_values: st.SearchStrategy[Any] = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**80), max_value=2**80)
    | st.floats()  # NaN and infinities included: json.dumps writes them as tokens
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=12,
)


def mutated(body: st.SearchStrategy[Any]) -> st.SearchStrategy[bytes]:
    """A body as JSON text, then perhaps a value swapped for a hostile token, an extra
    key, or the whole thing nested deep or cut short."""

    def mutate(value: Any, token: str, how: int) -> bytes:
        text = json.dumps(value, allow_nan=True)
        if how == 0 and isinstance(value, dict) and value:
            key = next(iter(value))
            value = dict(value)
            value[key] = "\x00MARK\x00"
            text = json.dumps(value).replace('"\\u0000MARK\\u0000"', token)
        elif how == 1:
            text = '{"\\ud800": ' + token + "}"  # a key JSON allows and UTF-8 cannot hold
        elif how == 2:
            text = "[" * 500 + text + "]" * 500
        elif how == 3:
            text = text[: len(text) // 2]
        return text.encode("utf-8", "surrogatepass")

    return st.builds(mutate, body, st.sampled_from(HOSTILE_TEXT), st.integers(0, 5))


def bodies(body_schema: dict[str, Any] | None, schema: dict[str, Any]) -> st.SearchStrategy[bytes]:
    shaped = from_schema(body_schema, schema) if body_schema else json_values
    return st.one_of(mutated(shaped), mutated(json_values), st.binary(max_size=200))


def assert_clean(r: Any, what: str) -> None:
    assert r.status_code < 500, f"{what}: {r.status_code} {r.text[:300]}"
    if r.headers.get("content-type", "").startswith("application/json") and r.content:

        def refuse(token: str) -> None:
            raise AssertionError(f"{what}: non-standard JSON {token} in the answer")

        json.loads(r.content.decode("utf-8"), parse_constant=refuse)


def test_every_operation_answers_every_body_below_500(
    client: TestClient, schema: dict[str, Any]
) -> None:
    token = client.post("/api/login", json={"pin": PIN}).json()["token"]
    client.cookies.clear()
    ops = operations(schema)
    assert len(ops) >= 10  # the schema lists the whole API

    @FUZZ
    @given(data=st.data())
    def run(data: st.DataObject) -> None:
        method, path, body_schema = data.draw(st.sampled_from(ops))
        body = data.draw(bodies(body_schema, schema))
        headers = {"content-type": data.draw(st.sampled_from(["application/json", "text/plain"]))}
        if data.draw(st.booleans()):
            headers["authorization"] = f"Bearer {token}"
        r = client.request(method, path, content=body, headers=headers)
        assert_clean(r, f"{method} {path} {body[:80]!r}")

    run()


def test_raw_http_garbage_gets_no_5xx() -> None:
    requests = st.one_of(
        st.binary(min_size=1, max_size=300).map(lambda b: b + b"\r\n\r\n"),
        st.builds(
            lambda m, p, h, v: (
                m + b" " + p + b" HTTP/1.1\r\nhost: x\r\n" + h + b": " + v + b"\r\n\r\n"
            ),
            st.sampled_from([b"GET", b"POST", b"PUT", b"DELETE", b"\x00", b"G ET"]),
            st.sampled_from([b"/api/status", b"/api/login", b"/%ff%fe", b"/" + b"a" * 3000, b"*"]),
            st.sampled_from([b"content-length", b"transfer-encoding", b"origin", b"x"]),
            st.binary(max_size=40).map(lambda b: b.replace(b"\r", b"").replace(b"\n", b"")),
        ),
    )
    with served() as server:

        @settings(derandomize=True, max_examples=60, deadline=None)
        @given(requests)
        def run(raw: bytes) -> None:
            with socket.create_connection((server.host, server.port), timeout=10) as s:
                s.sendall(raw)
                s.shutdown(socket.SHUT_WR)
                answer = b""
                try:
                    while chunk := s.recv(65536):
                        answer += chunk
                except (ConnectionResetError, TimeoutError):
                    pass
            status = answer[9:12]
            assert not status.startswith(b"5"), f"{raw[:100]!r}: {answer[:200]!r}"

        run()
