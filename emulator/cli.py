"""``imu-emulator``: send an emulated IMU's frames on a CAN bus in real time (or faster).

    imu-emulator --config imu.json -i socketcan -c vcan0 [--speed 1.0] [--duration S]
                 [--layout classic|fd] [-b BITRATE] [--fd] [--seed N] [--start-delay S]
                 [--summary FILE] [--ready-file FILE]

``--config`` is the JSON of :meth:`emulator.ImuConfig.to_dict` (the bench writes it from a
scenario; the emulator cannot read scenarios, which belong to the bench). The bus flags are
python-can's; omitted ones come from python-can's configuration file and environment
(``can.Bus()`` with no arguments). Ctrl-C or SIGTERM stops cleanly: a one-line summary
(frames sent, lateness p50/p99/max) on stderr and exit status 130 (SIGINT) or 143 (SIGTERM);
the handlers are in place from the first line of ``main()``, so a signal during start-up is the
same one line (``imu-emulator: interrupted by SIGINT``) and status. A bad config, a contract
mismatch or a bus that cannot be opened: one line on stderr and exit status 2.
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

PROG = "imu-emulator"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


class UsageError(Exception):
    """A command-line problem the user can fix: one line, exit status 2."""


SIGNAL_EXIT = {"SIGINT": 130, "SIGTERM": 143}


class _Interrupted(BaseException):
    """SIGINT / SIGTERM before the send loop's own handlers are in place (start-up)."""


def _early_handler(signum, _frame):
    raise _Interrupted(signal.Signals(signum).name)


def _float_arg(flag: str, *, minimum: float, inclusive: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
        ok = math.isfinite(v) and (v >= minimum if inclusive else v > minimum)
        if not ok:
            raise argparse.ArgumentTypeError(f"{flag} must be {'>=' if inclusive else '>'} {minimum:g}, got {text!r}")
        return v
    return parse


def _int_arg(flag: str, minimum: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{flag} must be >= {minimum}, got {text!r}")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Emulated strapdown RLG IMU on a CAN bus (paced, absolute deadlines).")
    p.add_argument("--config", required=True, metavar="FILE.json",
                   help="emulator configuration: the JSON of ImuConfig.to_dict() (written by the bench)")
    g = p.add_argument_group("CAN bus (python-can flags; omitted ones come from python-can's config and environment)")
    g.add_argument("-i", "--interface", default=None, help="python-can interface, e.g. socketcan, virtual, pcan")
    g.add_argument("-c", "--channel", default=None, help="channel, e.g. vcan0, can0")
    g.add_argument("-b", "--bitrate", type=_int_arg("--bitrate", 1), default=None, help="nominal bit rate, bit/s")
    g.add_argument("--data-bitrate", type=_int_arg("--data-bitrate", 1), default=None, help="CAN FD data bit rate, bit/s")
    g.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode (implied by --layout fd)")
    g.add_argument("--bus-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="extra keyword argument for can.Bus (repeatable, string value)")
    p.add_argument("--layout", choices=("classic", "fd"), default="classic", help="shipped wire contract layout")
    p.add_argument("--dbc", default=None, metavar="FILE", help="use this DBC file instead of a shipped layout")
    p.add_argument("--speed", type=_float_arg("--speed", minimum=0.0, inclusive=False), default=1.0,
                   help="multiple of real time (1.0 for a real bench)")
    p.add_argument("--duration", type=_float_arg("--duration", minimum=0.0, inclusive=True), default=None,
                   metavar="S", help="IMU seconds to send (default: until Ctrl-C / SIGTERM)")
    p.add_argument("--seed", type=_int_arg("--seed", 0), default=None,
                   help="random seed (default: fresh entropy, reported in the summary)")
    p.add_argument("--start-delay", type=_float_arg("--start-delay", minimum=0.0, inclusive=True), default=0.0,
                   metavar="S", help="wall seconds to wait before power-on (let receivers start)")
    p.add_argument("--summary", default=None, metavar="FILE.json", help="also write the summary as JSON")
    p.add_argument("--ready-file", default=None, metavar="FILE",
                   help="create this file once the bus is open and signals are handled (just before power-on)")
    return p


def _load_config(path: str):
    from emulator.config import ConfigError, ImuConfig

    try:
        text = Path(path).read_text()
    except OSError as err:
        raise UsageError(f"--config {path}: cannot read: {err.strerror or err}") from err
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise UsageError(f"--config {path}: not JSON: {err.msg} at line {err.lineno}") from err
    try:
        return ImuConfig.from_dict(data)
    except (ConfigError, TypeError) as err:
        raise UsageError(f"--config {path}: {err}") from err


def _open_bus(args, fd: bool):
    import can

    kw: dict = {}
    for item in args.bus_arg:
        if "=" not in item:
            raise UsageError(f"--bus-arg must be KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        kw[k] = v
    if args.interface:
        kw["interface"] = args.interface
    if args.channel is not None:
        kw["channel"] = args.channel
    if args.bitrate:
        kw["bitrate"] = args.bitrate
    if fd:
        kw["fd"] = True
        if args.data_bitrate:
            kw["data_bitrate"] = args.data_bitrate
    try:
        return can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError, TypeError, KeyError, NotImplementedError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        where = f"interface {kw.get('interface', '(from config)')!r} channel {kw.get('channel', '(from config)')!r}"
        raise UsageError(f"cannot open CAN bus, {where}: {reason}") from err


def _run(args) -> int:
    import numpy as np

    import dbc
    from emulator.config import ConfigError
    from emulator.generator import ImuGenerator
    from emulator.timing import RealClock
    from emulator.transmitter import Transmitter

    config = _load_config(args.config)
    try:
        contract = dbc.load_file(args.dbc) if args.dbc else dbc.load(args.layout)
    except dbc.DbcError as err:
        raise UsageError(str(err)) from err
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % (1 << 63))
    stop = threading.Event()
    caught: list[str] = []

    def on_signal(signum, _frame):
        caught.append(signal.Signals(signum).name)
        stop.set()

    old = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            old[s] = signal.signal(s, on_signal)
        except ValueError:  # not the main thread (embedded use): no signal handling
            pass
    bus = None
    try:
        bus = _open_bus(args, fd=args.fd or contract.is_fd)
        clock = RealClock()
        try:
            tx = Transmitter(bus, contract, config, clock=clock)
        except (ConfigError, dbc.DbcError) as err:
            raise UsageError(str(err)) from err
        gen = ImuGenerator(config, np.random.default_rng(seed))
        if args.ready_file:
            try:
                tmp = Path(args.ready_file + ".tmp")
                tmp.write_text(f"{seed}\n")
                os.replace(tmp, args.ready_file)  # atomic: a reader never sees it half written
            except OSError as err:
                raise UsageError(f"--ready-file {args.ready_file}: cannot write: {err.strerror or err}") from err
        if args.start_delay > 0:
            stop.wait(args.start_delay)
        if stop.is_set():
            stats = tx.stats
        else:
            try:
                stats = tx.run_paced(gen, args.duration, speed=args.speed, stop_event=stop)
            except (dbc.DbcError, OverflowError) as err:
                raise UsageError(f"transmission stopped: {err}") from err
    finally:
        if bus is not None:
            bus.shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    interrupted = caught[0] if caught else None
    line = f"{PROG}: {stats.summary_line()}, seed {seed}" + (f", stopped by {interrupted}" if interrupted else "")
    print(line, file=sys.stderr)
    if args.summary:
        summary = dict(stats.to_dict(), seed=seed, layout=contract.layout, interrupted=interrupted,
                       speed=args.speed, rate_hz=config.rate_hz)
        try:
            tmp = Path(args.summary + ".tmp")
            tmp.write_text(json.dumps(summary, indent=2) + "\n")
            os.replace(tmp, args.summary)  # atomic: a reader never sees half a summary
        except OSError as err:
            raise UsageError(f"--summary {args.summary}: cannot write: {err.strerror or err}") from err
    return SIGNAL_EXIT.get(interrupted, 130) if interrupted else 0


def main(argv: list[str] | None = None) -> int:
    # signals first, before the heavy imports: SIGINT / SIGTERM end in one line and 130 / 143 from here on
    old = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            old[s] = signal.signal(s, _early_handler)
        except ValueError:  # not the main thread (embedded use)
            pass
    status = 130
    try:
        try:
            args = build_parser().parse_args(argv)
            # python-can logs a warning before raising on a bus it cannot open: the raised error is our one line
            logging.getLogger("can").addHandler(logging.NullHandler())
            logging.getLogger("can").propagate = False
            status = _run(args)
        except UsageError as err:
            status = 2
            print(f"{PROG}: {err}", file=sys.stderr)
        except OSError as err:  # a file-system error not foreseen: one line, never a traceback
            status = 2
            where = f"{err.filename}: " if err.filename else ""
            print(f"{PROG}: {where}{err.strerror or err}", file=sys.stderr)
        except _Interrupted as sig:
            status = SIGNAL_EXIT[sig.args[0]]
            print(f"{PROG}: interrupted by {sig.args[0]}", file=sys.stderr)
    except _Interrupted as sig:  # a second signal while the first one's line was written
        status = SIGNAL_EXIT[sig.args[0]]
    finally:
        if argv is None and old:
            # the program itself: its status is decided; a signal in the interpreter's teardown is
            # ignored (an ignored signal stays ignored through the shutdown; a handler would not)
            for s in old:
                signal.signal(s, signal.SIG_IGN)
        else:  # called in-process: the caller's handlers back
            for s, h in old.items():
                signal.signal(s, h)
    return status


if __name__ == "__main__":
    sys.exit(main())
