"""The ``tflex`` command: ``serve | cert | run | sweep | soak | target``.

Bad input (unknown scenario, unknown or out-of-range parameter, malformed TOML, a busy
port) ends with one line on stderr naming what is wrong and exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

EXIT_USAGE = 2
SCENARIOS = (
    "thesis-1d",
    "thesis-2d",
    "hexapod-1d",
    "hexapod-2d",
    "hexapod-3d",
    "hexapod-1d-realistic",
    "hexapod-2d-realistic",
    "weights",
)
"""The built-in scenarios and sweeps named in the help (kept here, not imported: the
help must come fast; a test checks them against app.headless.scenarios)."""
SWEEPS = ("thesis-1d", "thesis-2d")


class CliError(Exception):
    """A one-line error for the operator or engineer at the command line."""


def parse_value(text: str) -> Any:
    from app.headless.scenarios import parse_value as parse

    return parse(text)


def _parse_sets(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise CliError(f"--set expects NAME=VALUE, got {item!r}")
        out[name.strip()] = parse_value(value.strip())
    return out


def _write_json(path: str | None, data: dict[str, Any]) -> None:
    if path is None:
        return
    public = {k: v for k, v in data.items() if not k.startswith("_")}
    try:
        Path(path).write_text(json.dumps(public, indent=2) + "\n")
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror}") from None


def _cell(value: Any) -> str:
    """One summary value as the table shows it: floats to 4 digits, a dict as its items
    (a nested dict, e.g. a percentile pair, in brackets)."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(
            f"{k}=[{_cell(v)}]" if isinstance(v, dict) else f"{k}={_cell(v)}"
            for k, v in value.items()
        )
    return str(value)


def _print_run(summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"run {summary.get('scenario')}", show_header=False)
    skip = {"apexes", "apex_times", "parameters"}
    for key, value in summary.items():
        if key in skip or (isinstance(value, list) and len(value) > 8):
            continue
        if key == "abs_rel_error":  # the spread: one row per estimate
            for name, pct in value.items():
                table.add_row(f"|rel error| {name} (%)", _cell(pct))
            continue
        table.add_row(key, _cell(value))
    if summary.get("apexes"):
        table.add_row("last apexes", ", ".join(f"{a:.3f}" for a in summary["apexes"][-5:]))
    Console(stderr=False).print(table)


def _recorder(path: str | None, scenario: str, plant: str) -> Any:
    """A recorder writing ``path`` (an MCAP file), or None; a folder that is missing fails
    here, before the run."""
    if path is None:
        return None
    from app.recording.recorder import Recorder

    folder = Path(path).resolve().parent
    if not folder.is_dir():
        raise CliError(f"--record {path}: the folder {folder.name!r} does not exist")
    try:
        return Recorder(path, metadata={"scenario": scenario, "plant": plant})
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror}") from None


def cmd_run(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from app.headless.scenarios import load_scenario

    scenario = load_scenario(args.scenario, _parse_sets(args.set))
    if scenario.kind == "weights":
        from app.headless.weights import run_weights

        summary = run_weights(scenario.plant_params)
        _print_run({"scenario": scenario.name, **summary})
        _write_json(args.json, {"scenario": scenario.name, **summary})
        return 0
    from app.headless.report import plot_run
    from app.headless.run import run_scenario

    recorder = _recorder(args.record, scenario.name, scenario.plant)
    with Progress(transient=True) as bar:
        task = bar.add_task(f"run {scenario.name}", total=scenario.run.duration)
        try:
            result = run_scenario(
                scenario,
                lambda t, _d: bar.update(task, completed=min(t, _d)),
                on_tick=None if recorder is None else recorder.tick,
            )
        finally:
            if recorder is not None:
                recorder.close()
    if recorder is not None:
        print(f"recording: {args.record} ({recorder.messages} messages)")
    _print_run(result.summary)
    _write_json(args.json, result.summary)
    if args.plot:
        plot_run(result, Path(args.plot))
        print(f"plot: {args.plot}")
    return 0


def _sweep_to_run(args: argparse.Namespace) -> tuple[Any, dict[int, Any], str | None]:
    """(sweep, cases already finished, JSON path) of ``tflex sweep``: a SWEEP, or the
    partial JSON of ``--resume FILE`` (its own definition, every --set already in it)."""
    from app.headless.partial import read_partial
    from app.headless.scenarios import load_sweep, with_params

    if args.resume is None:
        if args.sweep is None:
            raise CliError("give a SWEEP (built-in name or .toml) or --resume FILE")
        sweep = load_sweep(args.sweep)
        fixed = _parse_sets(args.set)
        if fixed:
            sweep = sweep.model_copy(update={"base": with_params(sweep.base, fixed)})
        return sweep, {}, args.json
    if args.sweep is not None or args.set or args.compare:
        raise CliError("--resume FILE continues the sweep FILE holds: no SWEEP, --set or --compare")
    sweep, previous = read_partial(Path(args.resume))
    return sweep, previous, args.json or args.resume


def _write_sweep_json(path: str | None, data: dict[str, Any]) -> None:
    """The finished sweep's JSON, in place of its partial JSON at once (a rename)."""
    from app.headless.partial import write_atomic

    if path is None:
        return
    public = {k: v for k, v in data.items() if not k.startswith("_")}
    try:
        write_atomic(Path(path), json.dumps(public, indent=2) + "\n")
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror}") from None


def cmd_sweep(args: argparse.Namespace) -> int:
    from app.headless.cluster import ClusterError
    from app.headless.report import plot_sweep
    from app.headless.scenarios import with_params
    from app.headless.sweep import run_sweep

    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers sets the local pool; a Dask cluster (--scheduler) has its own")
    sweep, previous, json_path = _sweep_to_run(args)
    variants: list[tuple[str, Any]] = [("", sweep)]
    if args.compare:
        name, sep, values = args.compare.partition("=")
        options = [v for v in values.split(",") if v.strip()]
        if not sep or len(options) < 2:
            raise CliError(f"--compare expects NAME=V1,V2[,...], got {args.compare!r}")
        variants = [
            (
                f"{name}={v}",
                sweep.model_copy(update={"base": with_params(sweep.base, {name: parse_value(v)})}),
            )
            for v in options
        ]
    # one sweep writes its partial JSON as its cases finish (for --resume)
    partial = Path(json_path) if json_path and len(variants) == 1 else None
    results: dict[str, dict[str, Any]] = {}
    for label, sw in variants:
        try:
            result = run_sweep(
                sw, args.workers, scheduler=args.scheduler, partial=partial, previous=previous
            )
        except ClusterError as exc:
            raise CliError(str(exc)) from None
        except KeyboardInterrupt:
            if partial is not None:
                print(
                    f"interrupted; continue with: tflex sweep --resume {partial}", file=sys.stderr
                )
            raise
        shown = {k: v for k, v in result.items() if not k.startswith("_") and k != "failed"}
        shown["failed"] = len(result["failed"])
        _print_run({"scenario": f"sweep {sweep.name} {label}".strip(), **shown})
        results[label] = result
    if len(results) == 1:
        _write_sweep_json(json_path, results[""])
        if args.plot:
            plot_sweep(results[""], Path(args.plot))
            print(f"plot: {args.plot}")
        return 0
    public = {
        k: {kk: vv for kk, vv in r.items() if not kk.startswith("_")} for k, r in results.items()
    }
    _write_json(json_path, {"sweep": sweep.name, "compare": public})
    if args.plot:
        from app.headless.report import plot_compare

        plot_compare(results, Path(args.plot))
        print(f"plot: {args.plot}")
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    from app.serve import serve

    return serve(
        plant=args.plant,
        host=args.host,
        port=args.port,
        viser_port=args.viser_port,
        target=args.target,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        record_dir=args.record_dir,
    )


def cmd_replay(args: argparse.Namespace) -> int:
    from app.replay import replay

    if not Path(args.file).is_file():
        raise CliError(f"no recording at {args.file}")
    try:
        return replay(
            args.file,
            args.speed,
            args.start,
            paused=args.paused,
            port=args.port,
            viser_port=args.viser_port,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None


def cmd_cert(args: argparse.Namespace) -> int:
    from app.api.tls import CertError, make_booth_cert

    try:
        made = make_booth_cert(Path(args.dir), args.name or None)
    except CertError as exc:
        raise CliError(str(exc)) from None
    ca = "new" if made.ca_made else "kept: devices that trust it need nothing new"
    print(f"booth CA    {made.ca} ({ca}); the tablet and the kiosk browser trust it")
    print(f"certificate {made.cert} for {', '.join(made.names)}")
    print(f"key         {made.key}")
    print(f"serve with  tflex serve --tls-cert {made.cert} --tls-key {made.key}")
    return 0


def cmd_target(args: argparse.Namespace) -> int:
    from app.target import serve_target

    kwargs: dict[str, Any] = {"port": args.port} if args.port is not None else {}
    if args.realtime_priority is not None:
        kwargs["realtime_priority"] = args.realtime_priority
    return serve_target(args.plant, args.host, **kwargs)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tflex-bounce")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _check_output_folders(args: argparse.Namespace) -> None:
    """Before a run: a --json or --plot file whose folder does not exist is an error now,
    not after the run."""
    for flag in ("json", "plot"):
        path = getattr(args, flag, None)
        if path and not Path(path).parent.is_dir():
            raise CliError(f"--{flag} {path}: the folder {Path(path).parent} does not exist")


def _serve_parser(sub: Any) -> None:
    s = sub.add_parser(
        "serve",
        help="the demo station: API, kiosk and operator pages, 3D scene",
        description="The demo station. It prints the kiosk and operator addresses and the "
        "operator PIN: a random 6-digit PIN at every start unless TFLEX_OPERATOR_PIN sets "
        "one (6 to 32 characters; a restart then keeps the tablets' PIN). Settings also "
        "come from TFLEX_* variables and a .env file. A busy port or a bad --target ends "
        "with one line and exit status 2.",
    )
    s.add_argument(
        "--plant",
        default=None,
        choices=["hexapod", "lumped", "bridge"],
        help="hexapod: the simulated T-Flex (default); lumped: the thesis's lumped 1D "
        "model; bridge: the real robot through its target (needs --target)",
    )
    s.add_argument("--host", default=None, help="listen address (TFLEX_HOST)")
    s.add_argument("--port", type=int, default=None, help="API and pages (TFLEX_PORT)")
    s.add_argument("--viser-port", type=int, default=None, help="3D scene (TFLEX_VISER_PORT)")
    s.add_argument("--target", default=None, help="HOST:PORT of the robot's target (bridge)")
    s.add_argument("--tls-cert", default=None, help="HTTPS certificate, PEM (TFLEX_TLS_CERT)")
    s.add_argument("--tls-key", default=None, help="its private key, PEM (TFLEX_TLS_KEY)")
    s.add_argument(
        "--record-dir",
        default=None,
        metavar="DIR",
        help="record a size-capped ring of recent hours and a black-box file for every lost"
        " ball, fault and e-stop here (TFLEX_RECORD_DIR, cap TFLEX_RECORD_CAP_MB)",
    )
    s.set_defaults(func=cmd_serve)


def _replay_parser(sub: Any) -> None:
    rp = sub.add_parser(
        "replay", help="play a recording (.mcap) back in the kiosk, operator page and scene"
    )
    rp.add_argument(
        "file",
        metavar="FILE.mcap",
        help="a recording: tflex run --record, a ring or black-box file",
    )
    rp.add_argument("--speed", type=float, default=1.0, help="playback speed (0.25: a quarter)")
    rp.add_argument("--from", dest="start", type=float, default=None, metavar="T",
                    help="start at this time of the recording (its own clock, s)")  # fmt: skip
    rp.add_argument("--port", type=int, default=None, help="the pages' port (default 8000)")
    rp.add_argument("--viser-port", type=int, default=None, help="the scene's port")
    rp.add_argument(
        "--paused",
        action="store_true",
        help="held at its start until the operator page resumes it",
    )
    rp.set_defaults(func=cmd_replay)


def _cert_parser(sub: Any) -> None:
    c = sub.add_parser("cert", help="the booth's HTTPS certificate (and its own CA)")
    c.add_argument("--dir", default="tls", help="where to write them (default: ./tls)")
    c.add_argument(
        "--name",
        action="append",
        default=[],
        metavar="HOST_OR_IP",
        help="a name or address the tablet uses (repeat; default: this PC's)",
    )
    c.set_defaults(func=cmd_cert)


def _run_parser(sub: Any) -> None:
    r = sub.add_parser("run", help="one scenario headless: summary, JSON, plot")
    r.add_argument("scenario", help=f"built-in name ({', '.join(SCENARIOS)}) or a .toml file")
    r.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    r.add_argument("--plot", metavar="FILE.png", help="plot the apexes against the reference")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter by its thesis name (repeat), e.g. k_c=2000 or plant.m_b=0.058",
    )
    r.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="record the run (samples, sensed states, setpoints, events, truth) as MCAP",
    )
    r.set_defaults(func=cmd_run)


def _sweep_parser(sub: Any) -> None:
    w = sub.add_parser(
        "sweep", help="a grid or random design of scenarios on all cores or a Dask cluster"
    )
    w.add_argument("sweep", nargs="?", help=f"built-in name ({', '.join(SWEEPS)}) or a .toml file")
    w.add_argument("--json", metavar="FILE", help="the results (the partial results meanwhile)")
    w.add_argument("--plot", metavar="FILE.png", help="plot the cases' figures")
    w.add_argument("--workers", type=int, default=None, help="local processes (default: cores)")
    w.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run the cases on this Dask distributed cluster (the 'cluster' extra)",
    )
    w.add_argument(
        "--resume",
        metavar="FILE",
        help="continue the interrupted sweep whose partial JSON is FILE (runs the missing cases)",
    )
    w.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="every case")
    w.add_argument(
        "--compare",
        metavar="NAME=V1,V2",
        help="run the sweep once per value and report them side by side (e.g. law=derived,thesis)",
    )
    w.set_defaults(func=cmd_sweep)


def _soak_parser(sub: Any) -> None:
    k = sub.add_parser("soak", help="an operator's booth day, accelerated, through the station")
    k.add_argument("--hours", type=float, default=9.0, help="simulated hours (default 9)")
    k.add_argument("--plant", default="lumped", choices=["lumped", "hexapod"])
    k.add_argument("--seed", type=int, default=0, help="the day's script and world")
    k.add_argument("--json", metavar="FILE")
    k.add_argument("--plot", metavar="FILE.png")
    k.set_defaults(func=cmd_soak)


def _report_parser(sub: Any) -> None:
    d = sub.add_parser("report", help="a booth day from its day log: figures and a plot")
    d.add_argument("day", metavar="DAY.sqlite", help="the day log (TFLEX_DATA_DIR/day.sqlite)")
    d.add_argument("--plot", metavar="FILE.png", help="bounces per hour, streaks, faults")
    d.set_defaults(func=cmd_report)


def _target_parser(sub: Any) -> None:
    t = sub.add_parser("target", help="a virtual T-Flex real-time target over UDP (simulator)")
    t.add_argument(
        "--plant", default="hexapod", choices=["hexapod", "lumped", "lumped-2d", "kinematic"]
    )
    t.add_argument("--host", default="127.0.0.1")
    t.add_argument("--port", type=int, default=None, help="UDP port (default: the protocol's)")
    t.add_argument(
        "--realtime-priority", type=int, default=None, help="SCHED_FIFO priority (as root)"
    )
    t.set_defaults(func=cmd_target)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tflex", description="T-Flex ball-bouncing demo station and its headless tools"
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)
    _serve_parser(sub)
    _replay_parser(sub)
    _cert_parser(sub)
    _run_parser(sub)
    _sweep_parser(sub)
    _soak_parser(sub)
    _report_parser(sub)
    _target_parser(sub)
    return p


def cmd_report(args: argparse.Namespace) -> int:
    from app.headless.day_report import plot_day, read_day, summary

    path = Path(args.day)
    if not path.is_file():
        raise CliError(f"no day log at {args.day}")
    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        raise CliError(f"--plot {args.plot}: its folder does not exist")
    try:
        day = read_day(path)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    figures = summary(day)
    _print_run({"scenario": f"day {path.name}", **figures})
    if args.plot:
        plot_day(day, Path(args.plot), f"booth day: {path.name}")
        print(f"plot: {args.plot}")
    return 0


def cmd_soak(args: argparse.Namespace) -> int:
    from app.headless.soak_report import soak_command

    try:
        soak_command(args.hours, args.plant, args.seed, args.json, args.plot)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return 0


def main(argv: list[str] | None = None) -> int:
    from pydantic import ValidationError

    from app.headless.scenarios import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_output_folders(args)
        return int(args.func(args))
    except (CliError, ScenarioError) as exc:
        print(f"tflex {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(x) for x in first["loc"])
        print(f"tflex {args.command}: {loc}: {first['msg']}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"tflex {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
