"""``dut-shim``: run the DUT shim on a CAN bus as a process of its own.

    dut-shim -i socketcan -c vcan0 --config shim.json [-b BITRATE] [--fd] [--layout classic|fd] [--speed S]

The configuration is JSON as written by ``ShimConfig.to_dict()`` (the bench writes it) or a
small TOML file with the same keys (top-level keys plus ``[alignment]``, ``[faults]``,
``[dither]`` tables). A bad configuration or a bus that cannot be opened gives one line on
stderr and exit status 2. SIGINT or SIGTERM stops the loop cleanly: one summary line on stderr,
exit status 0.
"""

from __future__ import annotations

import argparse
import logging
import json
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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # python-can logs a warning before raising on a bus it cannot open: the raised error is our one line
    logging.getLogger("can").addHandler(logging.NullHandler())
    logging.getLogger("can").propagate = False
    import can

    import dbc
    from dut_shim.config import ConfigError
    from dut_shim.runner import run_on_bus
    from dut_shim.shim import Shim

    if not args.speed > 0:
        print(f"{PROG}: --speed must be > 0, got {args.speed!r}", file=sys.stderr)
        return 2
    try:
        config = read_config(args.config)
        contract = dbc.load(args.layout or ("fd" if args.fd else "classic"))
        if contract.is_fd and not args.fd:
            raise ConfigError(f"--layout {contract.layout} needs --fd (its frames are CAN FD)")
        shim = Shim(config, contract)
    except (ConfigError, dbc.DbcError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    kwargs = {"receive_own_messages": False}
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
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.ready_file is not None:
            try:
                tmp = args.ready_file.with_name(args.ready_file.name + ".tmp")
                tmp.write_text(f"{os.getpid()}\n")
                os.replace(tmp, args.ready_file)  # atomic: a reader never sees it half written
            except OSError as err:
                print(f"{PROG}: --ready-file {args.ready_file}: cannot write: {err.strerror or err}", file=sys.stderr)
                return 2
        summary = run_on_bus(shim, bus, stop_event=stop, duration_s=args.duration, speed=args.speed)
    except can.CanError as err:
        print(f"{PROG}: bus error on {args.interface} channel {args.channel}: {err}", file=sys.stderr)
        return 2
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        bus.shutdown()
    print(f"{PROG}: {summary.line(shim)}", file=sys.stderr)
    if args.summary is not None:
        report = {"counters": dict(shim.counters), "state": shim.state.name.lower(), "fault_bits": shim.fault_bits,
                  "streams": {k: getattr(v, "name", str(v)) for k, v in shim.stream_states.items()}}
        try:
            args.summary.write_text(json.dumps(report, indent=2) + "\n")
        except OSError as err:
            print(f"{PROG}: --summary {args.summary}: cannot write: {err.strerror or err}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
