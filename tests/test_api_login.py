"""The PIN cannot be guessed: per-address and station-wide limits on wrong PINs, no
trust in proxy headers unless configured, PINs of at least 6 characters, the warning
for the operator, and a session that guessing never affects."""

from __future__ import annotations

import threading
import urllib.error
import urllib.request

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.api import create_app
from app.api.auth import Sessions
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.api import PIN
from tests.support.served import served


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def sessions(clock: Clock) -> Sessions:
    return Sessions(pin=PIN, ttl_s=3600.0, max_failures=5, window_s=60.0, clock=clock)


def test_ten_wrong_pins_a_minute_from_any_addresses_lock_every_new_login() -> None:
    clock = Clock()
    s = sessions(clock)
    token = s.attempt("10.0.0.250", PIN).token
    assert token is not None
    for i in range(10):  # ten addresses, one guess each: each is merely wrong
        clock.t += 1.0
        got = s.attempt(f"10.0.0.{i}", "000000")
        assert got.token is None and got.wait_s == 0
    got = s.attempt("10.0.0.99", PIN)  # an eleventh address, even with the right PIN
    assert got.token is None and got.limit == "station" and 0 < got.wait_s <= 60
    assert s.valid(token)  # the session logged in before is not affected
    report = s.report()
    assert report.wrong_pins_last_hour == 10 and report.refused_last_hour == 1
    assert report.logins_locked_for_s == pytest.approx(got.wait_s)
    clock.t += got.wait_s  # the oldest wrong PIN leaves the minute: one more may try
    assert s.attempt("10.0.0.99", PIN).token is not None
    assert s.report().wrong_pins_last_hour == 10
    clock.t += 3600.0
    assert s.report().wrong_pins_last_hour == 0


def test_the_station_budget_holds_a_sliding_minute() -> None:
    clock = Clock()
    s = sessions(clock)
    wrong = 0
    refused = 0
    for k in range(600):  # 39 addresses guessing every 0.5 s for five minutes
        clock.t += 0.5
        got = s.attempt(f"10.0.{k % 39}.1", "111111")
        refused += got.wait_s > 0
        wrong += got.wait_s == 0
    assert wrong <= 10 * 5 + 10 and refused >= 600 - 60
    times = list(s._wrong)
    assert all(b - a >= 60.0 for a, b in zip(times, times[10:], strict=False))


def test_concurrent_guesses_cannot_pass_the_budget() -> None:
    s = sessions(Clock())
    barrier = threading.Barrier(40)

    def guess(i: int) -> None:
        barrier.wait()
        s.attempt(f"10.1.0.{i}", "222222")

    threads = [threading.Thread(target=guess, args=(i,)) for i in range(40)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert s.report().wrong_pins_last_hour == 10 and s.report().refused_last_hour == 30


def test_the_per_address_lockout_stays() -> None:
    clock = Clock()
    s = sessions(clock)
    for _ in range(5):
        assert s.attempt("10.0.0.1", "000000").wait_s == 0
    got = s.attempt("10.0.0.1", PIN)
    assert got.limit == "client" and got.token is None
    assert s.attempt("10.0.0.2", PIN).token is not None  # another address may
    clock.t += 60.0
    assert s.attempt("10.0.0.1", PIN).token is not None


def app_client(host: str) -> TestClient:
    loop = ScriptedLoop(lumped_like_spec())
    settings = StationSettings.without_env_file(operator_pin=PIN, attract=False, realtime=False)
    rt = StationRuntime(loop, loop.spec, realtime=False)
    return TestClient(create_app(settings, rt, pin=PIN), client=(host, 50000))


def test_over_the_api_a_logged_in_operator_keeps_working_and_sees_the_warning() -> None:
    with app_client("10.9.0.1") as op:
        token = op.post("/api/login", json={"pin": PIN}).json()["token"]
        h = {"Authorization": f"Bearer {token}"}
        assert op.get("/api/session", headers=h).json()["wrong_pins_last_hour"] == 0
        app = op.app
        for i in range(12):
            guesser = TestClient(app, client=(f"10.9.1.{i}", 40000))  # no second lifespan
            r = guesser.post("/api/login", json={"pin": "999999"})
            assert r.status_code == (401 if i < 10 else 429)
        assert "at this station" in r.json()["detail"] and int(r.headers["retry-after"]) > 0
        assert op.post("/api/login", json={"pin": PIN}, headers=h).status_code == 429  # new logins
        assert op.post("/api/arm", headers=h).status_code == 200  # the session works
        report = op.get("/api/session", headers=h).json()
        assert report["wrong_pins_last_hour"] == 10 and report["refused_last_hour"] == 3
        assert report["logins_locked_for_s"] > 0
        assert TestClient(app).get("/api/session").status_code == 401  # operator only


def test_the_login_answer_carries_the_hour_s_wrong_pins() -> None:
    with app_client("10.9.0.2") as c:
        for _ in range(3):
            assert c.post("/api/login", json={"pin": "123456"}).status_code == 401
        out = c.post("/api/login", json={"pin": PIN}).json()
        assert out["wrong_pins_last_hour"] == 3


def test_the_cookie_is_secure_over_https_only() -> None:
    with app_client("10.9.0.3") as c:
        cookie = c.post("/api/login", json={"pin": PIN}).headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Secure" not in cookie
    loop = ScriptedLoop(lumped_like_spec())
    settings = StationSettings.without_env_file(operator_pin=PIN, attract=False, realtime=False)
    app = create_app(settings, StationRuntime(loop, loop.spec, realtime=False), pin=PIN)
    with TestClient(app, base_url="https://station") as c:
        cookie = c.post("/api/login", json={"pin": PIN}).headers["set-cookie"]
        assert "Secure" in cookie


@pytest.mark.parametrize("pin", ["8800", "12345", "change-me", "x" * 33])
def test_settings_refuse_a_short_or_placeholder_pin(pin: str) -> None:
    with pytest.raises(ValidationError, match="operator_pin"):
        StationSettings.without_env_file(operator_pin=pin)


def test_settings_accept_a_pin_of_six_and_make_one_when_none_is_set() -> None:
    assert StationSettings.without_env_file(operator_pin="880011").resolved_pin() == (
        "880011",
        False,
    )
    pin, made = StationSettings.without_env_file(operator_pin="").resolved_pin()
    assert made and len(pin) == 6 and pin.isdigit()


def test_the_scene_binds_where_the_station_does_unless_set_on_its_own(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("TFLEX_VISER_HOST", raising=False)
    monkeypatch.delenv("TFLEX_HOST", raising=False)
    assert StationSettings.without_env_file().scene_host == "0.0.0.0"
    assert StationSettings.without_env_file(host="127.0.0.1").scene_host == "127.0.0.1"
    monkeypatch.setenv("TFLEX_VISER_HOST", "0.0.0.0")
    assert StationSettings.without_env_file(host="127.0.0.1").scene_host == "0.0.0.0"


def _login(url: str, pin: str, forwarded: str) -> int:
    req = urllib.request.Request(
        f"{url}/api/login",
        data=f'{{"pin": "{pin}"}}'.encode(),
        headers={"content-type": "application/json", "x-forwarded-for": forwarded},
    )
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return int(r.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


def test_x_forwarded_for_from_loopback_does_not_reset_the_lockout() -> None:
    with served() as server:
        codes = [_login(server.url, "000000", f"198.51.100.{i}") for i in range(8)]
    assert codes == [401] * 5 + [429] * 3  # one client, whatever the header says


def test_a_configured_proxy_is_believed() -> None:
    with served(forwarded_allow_ips="127.0.0.1") as server:
        codes = [_login(server.url, "000000", "198.51.100.1") for _ in range(6)]
        other = _login(server.url, "000000", "198.51.100.2")
    assert codes == [401] * 5 + [429] and other == 401


def test_host_binds_the_scene_too() -> None:
    """With the station on 127.0.0.1 and no TFLEX_VISER_HOST, the scene's port is not
    reachable on the machine's other address."""
    import socket

    from app.api.tls import default_names

    outward = [n for n in default_names() if n.count(".") == 3 and not n.startswith("127.")]
    if not outward:
        pytest.skip("this machine has no address besides loopback")
    with served(host="127.0.0.1", viser_host=None) as st:
        vport = st.station.viser_server.get_port()
        with socket.create_connection(("127.0.0.1", vport), timeout=5):
            pass  # the kiosk's way in
        with pytest.raises(OSError), socket.create_connection((outward[0], vport), timeout=5):
            pass
