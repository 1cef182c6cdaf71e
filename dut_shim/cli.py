"""``dut-shim``: run the DUT shim on a CAN bus as a process of its own.

    dut-shim -i socketcan -c vcan0 --config shim.json [-b BITRATE] [--fd] [--layout classic|fd] [--speed S]

The configuration is JSON as written by ``ShimConfig.to_dict()`` (the bench writes it) or a
small TOML file with the same keys (top-level keys plus ``[alignment]``, ``[faults]``,
``[dither]`` tables). A bad configuration or a bus that cannot be opened gives one line on
stderr and exit status 2. SIGINT or SIGTERM, at any time (start-up, run, finalisation), stops
cleanly: one line on stderr, exit status 130 (SIGINT) or 143 (SIGTERM); the summary file, written
atomically (temporary file + rename), then says ``"interrupted": true`` and names the signal.
"""

from __future__ import annotations

import argparse
import logging
import json
import math
import os
import signal
import sys
import threading
from pathlib import Path

PROG = "dut-shim"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="DUT shim: an INS computer's self-alignment on a CAN bus")
    p.add_argument("-i", "--interface", default=None,
                   help="python-can interface (socketcan, virtual, pcan, ...); default: python-can's configuration")
    p.add_argument("-c", "--channel", default=None, help="python-can channel (vcan0, ...); default: python-can's configuration")
    p.add_argument("--config", required=True, type=Path, help="shim configuration: .json or .toml")
    p.add_argument("-b", "--bitrate", type=int, default=None, help="nominal bitrate in bit/s (where the interface takes one)")
    p.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode")
    p.add_argument("--layout", choices=("classic", "fd"), default=None,
                   help="wire contract layout (default: fd with --fd, else classic)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="pacing factor of the run (2 = twice real time): scales the shim's deadlines")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (real time)")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE.json",
                   help="at exit, write the counters, the alignment state and the fault bits as JSON")
    p.add_argument("--ready-file", type=Path, default=None, metavar="FILE",
                   help="create FILE once the bus is open and signals are handled (for a supervisor)")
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


class _Interrupted(BaseException):
    """A signal during start-up (raised from the handler: imports and bus set-up cannot poll)."""


class _Signals:
    """SIGINT/SIGTERM over the whole life: start-up raises, the run stops the loop, finalisation defers."""

    def __init__(self):
        self.signum: int | None = None
        self.phase = "start-up"
        self.stop = threading.Event()

    def __call__(self, signum, frame):
        if self.signum is None:
            self.signum = signum
        self.stop.set()
        if self.phase == "start-up":
            raise _Interrupted(signum)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def status(self) -> int:
        return 128 + self.signum if self.signum is not None else 0


def write_summary(path: Path, report: dict) -> None:
    """Write the summary JSON atomically: a temporary file in the same directory, then os.replace."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(json.dumps(report, indent=2) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def main(argv: list[str] | None = None) -> int:
    sigs = _Signals()
    old = {s: signal.signal(s, sigs) for s in (signal.SIGINT, signal.SIGTERM)}
    args = None
    try:
        args = build_parser().parse_args(argv)
        return _main(args, sigs)
    except _Interrupted:
        sigs.phase = "final"
        if args is not None and args.summary is not None:
            try:
                write_summary(args.summary, {"interrupted": True, "signal": sigs.name, "complete": False,
                                             "phase": "start-up"})
            except OSError:
                pass  # the one line below says what happened
        print(f"{PROG}: interrupted by {sigs.name} during start-up", file=sys.stderr)
        return sigs.status
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _main(args: argparse.Namespace, sigs: _Signals) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"{PROG}: --duration must be a finite number of seconds > 0, got {args.duration!r}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.speed) and args.speed > 0):
        print(f"{PROG}: --speed must be > 0, got {args.speed!r}", file=sys.stderr)
        return 2
    if args.summary is not None and (args.summary.is_dir() or not args.summary.parent.is_dir()):
        print(f"{PROG}: --summary {args.summary}: not a file in an existing directory", file=sys.stderr)
        return 2
    # python-can logs a warning before raising on a bus it cannot open: the raised error is our one line
    logging.getLogger("can").addHandler(logging.NullHandler())
    logging.getLogger("can").propagate = False
    import can

    import dbc
    from dut_shim.config import ConfigError
    from dut_shim.runner import RunSummary, run_on_bus
    from dut_shim.shim import Shim

    try:
        config = read_config(args.config)
        contract = dbc.load(args.layout or ("fd" if args.fd else "classic"))
        if contract.is_fd and not args.fd:
            raise ConfigError(f"--layout {contract.layout} needs --fd (its frames are CAN FD)")
        shim = Shim(config, contract)
    except (ConfigError, dbc.DbcError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    # only the IMU's frames reach the process: filtered in the kernel where the interface can
    # (SocketCAN), else by python-can; a flood on other IDs then costs the shim nothing
    filters = [{"can_id": fid, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
               for fid, ext in shim.receive_ids]
    kwargs = {"receive_own_messages": False, "can_filters": filters}
    if args.interface is not None:
        kwargs["interface"] = args.interface
    if args.channel is not None:
        kwargs["channel"] = args.channel
    if args.bitrate is not None:
        kwargs["bitrate"] = args.bitrate
    if args.fd:
        kwargs["fd"] = True
    try:
        bus = can.Bus(**kwargs)
    except Exception as err:  # python-can raises CanError, OSError, ValueError, ImportError... per interface
        print(f"{PROG}: cannot open {args.interface} channel {args.channel}: {err}", file=sys.stderr)
        return 2
    summary = RunSummary()
    status = 0
    try:
        if args.ready_file is not None:
            try:
                tmp = args.ready_file.with_name(args.ready_file.name + ".tmp")
                tmp.write_text(f"{os.getpid()}\n")
                os.replace(tmp, args.ready_file)  # atomic: a reader never sees it half written
            except OSError as err:
                print(f"{PROG}: --ready-file {args.ready_file}: cannot write: {err.strerror or err}", file=sys.stderr)
                return 2
        sigs.phase = "run"
        if not sigs.stop.is_set():
            run_on_bus(shim, bus, stop_event=sigs.stop, duration_s=args.duration, speed=args.speed, summary=summary)
    except can.CanError as err:
        print(f"{PROG}: bus error on {args.interface} channel {args.channel}: {err}", file=sys.stderr)
        status = 2
    finally:
        sigs.phase = "final"
        bus.shutdown()
    if args.summary is not None:
        while True:  # a signal during the write: write again, marked interrupted
            interrupted = sigs.signum
            report = {"counters": dict(shim.counters), "state": shim.state.name.lower(), "fault_bits": shim.fault_bits,
                      "streams": {k: getattr(v, "name", str(v)) for k, v in shim.stream_states.items()},
                      **summary.as_dict(),
                      "interrupted": interrupted is not None, "signal": sigs.name or None,
                      "complete": interrupted is None and status == 0}
            try:
                write_summary(args.summary, report)
            except OSError as err:
                print(f"{PROG}: --summary {args.summary}: cannot write: {err.strerror or err}", file=sys.stderr)
                return 2
            if sigs.signum == interrupted:
                break
    if sigs.signum is not None:
        print(f"{PROG}: stopped by {sigs.name}: {summary.line(shim)}", file=sys.stderr)
        return sigs.status
    if status == 0:
        print(f"{PROG}: {summary.line(shim)}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
