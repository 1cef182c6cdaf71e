"""``dut-shim``: run the DUT shim on a CAN bus as a process of its own.

    dut-shim -i socketcan -c vcan0 --config shim.json [-b BITRATE] [--fd] [--data-bitrate BITRATE]
             [--timing K=V ...] [--bus-kwargs K=V ...] [--bus-arg K=V]... [--layout classic|fd] [--speed S]
             [--duration S] [--summary FILE] [--ready-file FILE]

The configuration is JSON as written by ``ShimConfig.to_dict()`` (the bench writes it) or a
small TOML file with the same keys (top-level keys plus ``[alignment]``, ``[faults]``,
``[dither]`` tables). The bus flags are python-can's (:mod:`dbc.program`), the same as
``imu-emulator``'s; so is the layout rule: ``--layout``, else fd with ``--fd``, else classic, the
bus in CAN FD mode with ``--fd`` or an FD layout. A bad configuration or a bus that cannot be
opened gives one line on stderr and exit status 2. SIGINT or SIGTERM, at any time (start-up,
run, finalisation), stops cleanly: one line on stderr, exit status 130 (SIGINT) or 143
(SIGTERM); the summary file, written atomically (temporary file + rename), then says
``"interrupted": true`` and names the signal.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from dbc import program

PROG = "dut-shim"


def build_parser() -> argparse.ArgumentParser:
    p = program.Parser(prog=PROG, description="DUT shim: an INS computer's self-alignment on a CAN bus")
    program.add_version_argument(p)
    program.add_bus_arguments(p)
    p.add_argument("--config", required=True, type=Path, help="shim configuration: .json or .toml")
    program.add_layout_arguments(p)
    p.add_argument("--speed", type=float, default=1.0,
                   help="pacing factor of the run (2 = twice real time): scales the shim's deadlines")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (real time)")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE.json",
                   help="at exit, write the counters, the alignment state and the fault bits as JSON")
    p.add_argument("--ready-file", type=Path, default=None, metavar="FILE",
                   help="create FILE once the bus is open and signals are handled (for a supervisor)")
    program.add_realtime_arguments(p)  # --realtime [--cpu N]: the loop thread at SCHED_FIFO where permitted
    return p


def read_config(path: Path):
    """A ShimConfig from a .json or .toml file; raises ConfigError naming the file and the problem."""
    from dut_shim.config import ConfigError, ShimConfig

    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read configuration {path}: {err.strerror or err}") from err
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix == ".toml":
            try:
                import tomllib
            except ImportError:  # Python 3.10
                import tomli as tomllib

            data = tomllib.loads(text)
        else:
            raise ConfigError(f"configuration {path} must end in .json or .toml, got {suffix or 'no suffix'!r}")
    except (json.JSONDecodeError, ValueError) as err:
        if isinstance(err, ConfigError):
            raise
        raise ConfigError(f"configuration {path} is not valid {suffix[1:].upper()}: {err}") from err
    try:
        return ShimConfig.from_dict(data)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
    except TypeError as err:  # a table given where a value belongs, etc.
        raise ConfigError(f"{path}: {err}") from err


def write_summary(path: Path, report: dict) -> None:
    """Write the summary JSON atomically (:func:`dbc.program.write_atomic`)."""
    program.write_atomic(path, json.dumps(report, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parsed: list[argparse.Namespace] = []

    def body(signals: program.Signals) -> int:
        parsed.append(build_parser().parse_args(argv))
        return _main(parsed[0], signals)

    def on_interrupt(sig: program.Interrupted) -> str:
        # a signal during start-up (raised from the handler: imports and bus set-up cannot poll)
        if parsed and parsed[0].summary is not None:
            try:
                write_summary(parsed[0].summary, {"interrupted": True, "signal": sig.signal_name, "complete": False,
                                                  "phase": "start-up"})
            except OSError:
                pass  # the one line says what happened
        return " during start-up"

    return program.run_program(PROG, body, argv=argv, on_interrupt=on_interrupt)


def _main(args: argparse.Namespace, signals: program.Signals) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"{PROG}: --duration must be a finite number of seconds > 0, got {args.duration!r}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.speed) and args.speed > 0):
        print(f"{PROG}: --speed must be > 0, got {args.speed!r}", file=sys.stderr)
        return 2
    if args.cpu is not None and not args.realtime:
        print(f"{PROG}: --cpu {args.cpu} needs --realtime", file=sys.stderr)
        return 2
    if args.summary is not None and (args.summary.is_dir() or not args.summary.parent.is_dir()):
        print(f"{PROG}: --summary {args.summary}: not a file in an existing directory", file=sys.stderr)
        return 2
    program.silence_can_logger()
    import can

    import dbc
    from dut_shim.config import ConfigError
    from dut_shim.runner import RunSummary, run_on_bus
    from dut_shim.shim import Shim

    try:
        config = read_config(args.config)
        contract = program.load_contract(args)  # --layout, else fd with --fd, else classic
        shim = Shim(config, contract)
    except (ConfigError, dbc.DbcError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    # only the IMU's frames reach the process: filtered in the kernel where the interface can
    # (SocketCAN), else by python-can; a flood on other IDs then costs the shim nothing
    filters = [{"can_id": fid, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
               for fid, ext in shim.receive_ids]
    kwargs = program.bus_kwargs(args, fd=program.bus_is_fd(args, contract))
    bus = program.open_bus(kwargs, receive_own_messages=False, can_filters=filters)
    summary = RunSummary()
    status = 0
    realtime = None
    # from here on a signal only stops the loop (run) or marks the summary (finalisation)
    with signals.deferred():
        try:
            if args.ready_file is not None:
                program.write_ready_file(args.ready_file, f"{os.getpid()}")
            if args.realtime:  # this thread runs the loop: SCHED_FIFO (and the CPU) where permitted
                realtime = program.enter_realtime(args.cpu)
                print(f"{PROG}: {realtime.message}", file=sys.stderr)
            if not signals.stop.is_set():
                run_on_bus(shim, bus, stop_event=signals.stop, duration_s=args.duration, speed=args.speed,
                           summary=summary)
        except can.CanError as err:
            print(f"{PROG}: bus error, {program.describe_bus(kwargs)}: {program.reason(err)}", file=sys.stderr)
            status = 2
        finally:
            if realtime is not None:  # real time for the loop only, not for the summary and the exit
                realtime.restore()
            bus.shutdown()
        if args.summary is not None:
            while True:  # a signal during the write: write again, marked interrupted
                interrupted = signals.caught
                report = {"counters": dict(shim.counters), "state": shim.state.name.lower(),
                          "fault_bits": shim.fault_bits,
                          "streams": {k: getattr(v, "name", str(v)) for k, v in shim.stream_states.items()},
                          **summary.as_dict(),
                          "interrupted": interrupted is not None, "signal": interrupted,
                          "complete": interrupted is None and status == 0}
                try:
                    write_summary(args.summary, report)
                except OSError as err:
                    print(f"{PROG}: --summary {args.summary}: cannot write: {err.strerror or err}", file=sys.stderr)
                    return 2
                if signals.caught == interrupted:
                    break
    if signals.caught is not None:
        print(f"{PROG}: stopped by {signals.caught}: {summary.line(shim)}", file=sys.stderr)
        return signals.exit_status
    if status == 0:
        print(f"{PROG}: {summary.line(shim)}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
