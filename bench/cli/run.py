"""`imu-bench run SCENARIO`: run a scenario, record it, judge it against the oracle."""

from __future__ import annotations

import sys
from pathlib import Path

from bench.run.buses import BusSpec, add_bus_arguments
from dbc import program
from bench.errors import BenchError, InputError

NAME = "run"
HELP = "run a scenario end to end, record every frame, and judge the DUT against the oracle"


def _speed(text: str) -> float:
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed must be a number > 0, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"--speed must be a number > 0, got {text!r}")
    return v


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario file (TOML) or the name of a shipped scenario (see `imu-bench scenarios`)")
    add_bus_arguments(p)
    p.add_argument("--dut-channel", default=None, metavar="CHANNEL",
                   help="the DUT's own channel on the same interface (-i): the emulator sends on -c, the bench's "
                        "fault gateway forwards between the two and injects the scenario's [[faults]] (needed for "
                        "[[faults]] across processes; see docs/faults.md)")
    p.add_argument("--speed", type=_speed, default=None,
                   help="pacing for runs on a real interface, x real time (default: the scenario's run.speed, else 1.0)")
    p.add_argument("--dut", choices=("shim", "external"), default="shim",
                   help="'shim': run the DUT shim; 'external': a real INS computer is on the bus")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder, new or empty (default: a new runs/<name>-<timestamp>-<n>/)")
    p.add_argument("--force", action="store_true",
                   help="let --out replace a previous run (deleted only once the new run is complete)")
    p.add_argument("--log-format", default=".log", choices=(".log", ".asc", ".blf", ".csv", ".trc", ".mf4"),
                   help="frame log format by extension (default .log, candump format)")
    p.add_argument("--json", type=Path, default=None, help="also write the result to this file")
    p.add_argument("--report", type=Path, default=None, metavar="FILE.html",
                   help="also write one self-contained HTML page: verdict, checks, plot, faults, thresholds, manifest")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE.xml",
                   help="also write JUnit XML for CI: one testcase per check, failures with the numbers")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds of IMU time (default: the scenario's end)")
    p.add_argument("--no-plot", action="store_true", help="do not write plot.png")
    p.add_argument("--results-only", action="store_true",
                   help="no frames log and no plot (campaigns): the monitor still checks every frame, the verdict "
                        "is the same; result.json says run.recording false (in-process runs only)")
    program.add_realtime_arguments(p)  # --realtime [--cpu N]: the emulator's, across processes
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no table: the verdict line only")


def run(args) -> int:
    from bench.store.rundir import check_output_file
    from bench.sigguard import GUARD
    from bench.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    from bench.cli.preflight import preflight_run  # --duration, clobbered inputs, size bound (see that module)

    preflight_run(args, scenario)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration}")
    if args.dut == "external" and args.interface in (None, "virtual") and args.channel is None:
        raise InputError("--dut external needs a real bus: give -i and -c")
    _check_dut_channel(args)
    bus = None
    if args.interface is not None and args.interface != "virtual" or args.channel is not None:
        bus = BusSpec.from_args(args)
    if (args.realtime or args.cpu is not None) and bus is None:
        raise InputError("--realtime is for paced runs across processes (give -i and -c); an in-process run is "
                         "lock-step, with no clock to keep")
    if getattr(args, "results_only", False) and bus is not None:
        raise InputError(f"--results-only is for in-process runs; this run is on {bus.describe()}, recorded")
    if bus is None:
        _say_configured_bus_unused(args)
    speed = args.speed if args.speed is not None else float(getattr(scenario.run, "speed", 1.0) or 1.0)
    if args.json is not None:  # refused before the run, not after it
        check_output_file(args.json, "--json")
    _check_reports(args, scenario)
    from bench.oracle.verdict import swallow_warning

    warning = swallow_warning(scenario, args.duration)  # after every refusal, before the run: a pass would say nothing
    if warning:
        print(warning, file=sys.stderr)
    # from the run directory's creation to the last line printed, a signal only sets a flag: the run
    # stops at its next sample and is finalised "interrupted", or, once committed, its verdict stands
    with GUARD.deferred():
        return _run_and_report(args, scenario, bus, speed)


def _check_dut_channel(args) -> None:
    """--dut-channel: a run across processes only, and a channel other than -c (checked before anything opens)."""
    ch = args.dut_channel
    if ch is None:
        return
    if args.interface in (None, "virtual") and args.channel is None:
        raise InputError(f"--dut-channel {ch}: a second channel is for a run across processes; give -i and -c "
                         f"(the IMU's channel) too")
    if not str(ch).strip():
        raise InputError("--dut-channel must name a channel, got ''")
    if args.channel is not None and str(ch) == str(args.channel):
        raise InputError(f"--dut-channel {ch} is the IMU's channel (-c {args.channel}): the gateway needs two "
                         f"channels, the IMU's and the DUT's")


def _say_configured_bus_unused(args) -> None:
    """No -i / -c, so the run is in process and lock-step (deterministic, fast) even when python-can's
    configuration (CAN_INTERFACE / CAN_CHANNEL, ~/.canrc...) names a bus: one line says so and how
    to select that bus. record, replay and the two programs open the configured bus."""
    if args.interface is not None:  # -i virtual: in process, asked for
        return
    import can.util

    try:
        cfg = can.util.load_config()
    except Exception:  # noqa: BLE001 - none named (python-can refuses "no interface") or one it cannot load
        return
    interface, channel = cfg.get("interface"), cfg.get("channel")
    if not interface or interface == "virtual":
        return
    flags = f"-i {interface}" + (f" -c {channel}" if channel not in (None, "") else "")
    print(f"imu-bench run: python-can's configuration names interface {interface!r} channel {channel!r}; "
          f"this run goes in process (lock-step, no bus); to run on that bus give {flags}", file=sys.stderr)


def _run_and_report(args, scenario, bus, speed) -> int:
    from bench.run import runner
    from bench.report.artifacts import summary_table, write_json
    from bench.sigguard import GUARD, flush_stdout

    out = args.out or runner.default_out_dir(scenario.name)
    opts = runner.RunOptions(out_dir=out, bus=bus, speed=speed, dut=args.dut, dut_channel=args.dut_channel,
                             realtime=args.realtime, cpu=args.cpu, log_name="frames" + args.log_format,
                             progress=(not args.quiet) and sys.stderr.isatty(), plot=not args.no_plot,
                             duration_s=args.duration, force=args.force,
                             # -i virtual: python-can's virtual bus; no -i: the in-memory transport (the same bytes)
                             transport="virtual" if args.interface == "virtual" else "memory",
                             results_only=bool(getattr(args, "results_only", False)))
    result = runner.run(scenario, opts).to_json()
    json_error = None
    if args.json:
        try:
            write_json(args.json, result)
        except OSError as err:  # the run's own artifacts are written and kept: exit 2, not the verdict's code
            json_error = err
    report_errors = {}
    if getattr(args, "report", None) or getattr(args, "junit", None):
        from bench.report.files import write_run_reports

        report_errors = write_run_reports(result, out, args.report, args.junit)
    if args.quiet:
        print(f"{scenario.name}: {result['verdict']}")
        if result["verdict"] != "pass":  # why it failed or could not be judged: one indented line each
            for reason in result["reasons"]:
                print(f"  {reason}")
    else:
        print(summary_table(result))
        print(f"artifacts in {out}")
    flush_stdout()  # a full stdout: one line and exit 2, the run's files kept
    if GUARD.caught:  # a signal after the run was committed: its files say "complete", its verdict stands
        print(f"imu-bench: {GUARD.caught} came after the run was complete; its verdict stands", file=sys.stderr)
    if json_error is not None:
        raise BenchError(f"--json {args.json}: cannot write: {json_error.strerror or json_error}; "
                         f"the run's artifacts are in {out}")
    for key, err in report_errors.items():
        flag, path = ("--report", args.report) if key == "html" else ("--junit", args.junit)
        raise BenchError(f"{flag} {path}: cannot write: {err.strerror or err}; the run's artifacts are in {out}")
    return {"pass": 0, "fail": 1, "inconclusive": 3}.get(result["verdict"], 1)


def _check_reports(args, scenario) -> None:
    """--report / --junit: writable, never an input, never another output of the run (before the run)."""
    import os

    from bench.store import clobber
    from bench.store.rundir import check_output_file

    mine = [(f, p) for f, p in (("--report", getattr(args, "report", None)), ("--junit", getattr(args, "junit", None)))
            if p is not None]
    for flag, path in mine:
        check_output_file(path, flag)
    if scenario.source is not None:
        clobber.refuse_clobber(mine, [("the scenario", Path(scenario.source))])
    others = [("--json", args.json)] if args.json is not None else []
    if args.out is not None:
        others += clobber.run_outputs(args.out)
    for i, (flag, path) in enumerate(mine):
        for oflag, other in others + mine[:i]:
            if os.path.abspath(path) == os.path.abspath(other):
                raise InputError(f"{flag} {path} is the same file as {oflag} {other}: each output needs its own file")
