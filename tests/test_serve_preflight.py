"""``tflex serve`` before it builds anything: a busy port or a bridge without a usable
target is one line and exit status 2, with nothing printed on stdout (no banner, no PIN)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from app.serve import check_target, host_addresses, preflight
from app.station.settings import StationSettings


def settings(**values: object) -> StationSettings:
    return StationSettings.without_env_file(operator_pin="123456", **values)


@pytest.mark.parametrize(
    ("target", "words"),
    [
        ("foo", "expected HOST:PORT"),
        ("127.0.0.1:99999", "from 1 to 65535"),
        ("127.0.0.1:x", "from 1 to 65535"),
        (":5005", "expected HOST:PORT"),
        ("nosuchhost.invalid:5005", "cannot be resolved"),
    ],
)
def test_a_bad_bridge_target_is_named(target: str, words: str) -> None:
    why = check_target(target)
    assert why is not None and words in why and target in why


def test_a_good_target_and_free_ports_pass() -> None:
    assert check_target("127.0.0.1:5005") is None
    assert preflight(settings(plant="lumped", port=0, viser_port=0)) is None
    shown = host_addresses()  # a tablet's addresses: loopback only when there is no other
    assert shown == ["127.0.0.1"] or not any(a.startswith("127.") for a in shown)
    assert all(len(a.split(".")) == 4 for a in shown)


def test_the_bridge_without_a_target_is_named() -> None:
    why = preflight(settings(plant="bridge"))
    assert why is not None and "--target HOST:PORT" in why


def test_a_busy_port_is_one_line_and_exit_status_2() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        why = preflight(settings(plant="lumped", host="127.0.0.1", port=port, viser_port=0))
        assert why is not None and f"port {port} (the API and pages)" in why and "--port" in why
        why = preflight(settings(plant="lumped", host="127.0.0.1", port=0, viser_port=port))
        assert why is not None and "the 3D scene" in why and "--viser-port" in why
        cmd = [sys.executable, "-m", "app", "serve", "--plant", "lumped", "--host", "127.0.0.1"]
        run = subprocess.run(
            [*cmd, "--port", str(port)],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert run.returncode == 2, run.stderr
    assert run.stdout == ""  # no banner and no PIN that would not work
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tflex serve: port "), lines


def test_version_and_the_serve_help_name_the_pin(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    with pytest.raises(SystemExit) as out:
        main(["--version"])
    assert out.value.code == 0 and capsys.readouterr().out.startswith("tflex 0.")
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "TFLEX_OPERATOR_PIN" in text and "operator PIN" in text


def test_the_help_names_every_built_in_scenario_and_sweep() -> None:
    from app.cli import SCENARIOS, SWEEPS
    from app.headless.scenarios import BUILTIN_SCENARIOS, BUILTIN_SWEEPS

    assert set(SCENARIOS) == set(BUILTIN_SCENARIOS) and set(SWEEPS) == set(BUILTIN_SWEEPS)


def test_a_plot_into_a_missing_folder_fails_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    missing = tmp_path / "nowhere" / "run.png"
    assert main(["run", "thesis-1d", "--plot", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"tflex run: --plot {missing}: the folder {missing.parent} does not exist"
    assert not missing.parent.exists()
