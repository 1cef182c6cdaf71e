"""``imu-emulator``: send an emulated IMU's frames on a CAN bus in real time (or faster).

    imu-emulator --config imu.json -i socketcan -c vcan0 [-b BITRATE] [--fd] [--data-bitrate BITRATE]
                 [--timing K=V ...] [--bus-kwargs K=V ...] [--bus-arg K=V]... [--layout classic|fd | --dbc FILE]
                 [--speed 1.0] [--duration S] [--seed N] [--start-delay S] [--summary FILE] [--ready-file FILE]
                 [--realtime [--cpu N]] [--spin-margin-us US]

``--config`` is the JSON of :meth:`emulator.ImuConfig.to_dict` (the bench writes it from a
scenario; the emulator cannot read scenarios, which belong to the bench). The bus flags are
python-can's (:mod:`dbc.program`); omitted ones come from python-can's configuration file and
environment. The layout: ``--dbc``, else ``--layout``, else fd with ``--fd``, else classic; the
bus is in CAN FD mode with ``--fd`` or an FD layout (the same rule as ``dut-shim``). Ctrl-C or
SIGTERM stops cleanly: a one-line summary (frames sent, lateness p50/p99/max) on stderr and exit
status 130 (SIGINT) or 143 (SIGTERM); the handlers are in place from the first line of
``main()``, so a signal during start-up is the same one line (``imu-emulator: interrupted by
SIGINT``) and status. A bad config, a contract mismatch or a bus that cannot be opened: one line
on stderr and exit status 2.

Before any frame is sent, the bus load of the paced run is checked against the bit rate
(``-b`` / ``--data-bitrate``, or python-can's configuration; no check without a bit rate, as on the
virtual bus): above 80 % of the wire's capacity with worst-case bit stuffing a one-line warning,
above 100 % the one-line error and exit status 2 (:func:`dbc.busload.check_paced`).

``--realtime``: SCHED_FIFO (and with ``--cpu N`` affinity to CPU N) where permitted; where not, one
line on stderr says what was refused and why, and the run goes on without it
(:func:`dbc.program.enter_realtime`). ``--spin-margin-us``: the spin before each deadline
(:data:`emulator.pacing.SPIN_MARGIN_S`; 0: sleep only).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dbc import program
from dbc.program import UsageError

PROG = "imu-emulator"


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
    number = program.finite_number
    p = program.Parser(prog=PROG, description="Emulated strapdown RLG IMU on a CAN bus (paced, absolute deadlines).")
    program.add_version_argument(p)
    p.add_argument("--config", required=True, metavar="FILE.json",
                   help="emulator configuration: the JSON of ImuConfig.to_dict() (written by the bench)")
    program.add_bus_arguments(p)
    program.add_layout_arguments(p, dbc_file=True)
    p.add_argument("--speed", type=number("--speed", minimum=0.0, inclusive=False), default=1.0,
                   help="multiple of real time (1.0 for a real bench)")
    p.add_argument("--duration", type=number("--duration", minimum=0.0, inclusive=True), default=None,
                   metavar="S", help="IMU seconds to send (default: until Ctrl-C / SIGTERM)")
    p.add_argument("--seed", type=_int_arg("--seed", 0), default=None,
                   help="random seed (default: fresh entropy, reported in the summary)")
    p.add_argument("--start-delay", type=number("--start-delay", minimum=0.0, inclusive=True), default=0.0,
                   metavar="S", help="wall seconds to wait before power-on (let receivers start)")
    p.add_argument("--summary", default=None, metavar="FILE.json", help="also write the summary as JSON")
    p.add_argument("--ready-file", default=None, metavar="FILE",
                   help="create this file once the bus is open and signals are handled (just before power-on)")
    program.add_realtime_arguments(p)
    p.add_argument("--spin-margin-us", type=number("--spin-margin-us", minimum=0.0, inclusive=True), default=None,
                   metavar="US", help="spin this long before each deadline after the sleep (default 300; 0: no spin)")
    return p


def _check_bus_load(args, contract, config, kwargs) -> None:
    """The paced run's frames against the wire's capacity: a warning above 80 %, refused above 100 %."""
    from dbc import busload

    bitrate, data_bitrate = program.configured_bitrates(kwargs)
    if bitrate is None:
        return  # no bit rate given (the virtual bus, or python-can's configuration holds none): no wire to check
    load = busload.check_paced(contract, config.rate_hz, args.speed, bitrate, data_bitrate)
    if load.refuse:
        raise UsageError(load.message)
    if load.warn:
        program.say(f"{PROG}: {load.message}")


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


def _run(args, signals: program.Signals) -> int:
    import numpy as np

    import dbc
    from emulator.config import ConfigError
    from emulator.generator import ImuGenerator
    from emulator.timing import RealClock
    from emulator.transmitter import Transmitter

    config = _load_config(args.config)
    contract = program.load_contract(args)  # --dbc, else --layout, else fd with --fd, else classic
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % (1 << 63))
    kwargs = program.bus_kwargs(args, fd=program.bus_is_fd(args, contract))
    if args.cpu is not None and not args.realtime:
        raise UsageError(f"--cpu {args.cpu} needs --realtime")
    _check_bus_load(args, contract, config, kwargs)
    # from here a signal only stops the send loop: the summary says how far it got
    realtime = None
    with signals.deferred():
        bus = program.open_bus(kwargs)
        try:
            try:
                tx = Transmitter(bus, contract, config, clock=RealClock())
            except (ConfigError, dbc.DbcError) as err:
                raise UsageError(str(err)) from err
            gen = ImuGenerator(config, np.random.default_rng(seed))
            if args.ready_file:
                program.write_ready_file(args.ready_file, f"{seed}")
            if args.realtime:  # this thread sends: it gets SCHED_FIFO (and the CPU) where permitted
                realtime = program.enter_realtime(args.cpu)
                program.say(f"{PROG}: {realtime.message}")
            if args.start_delay > 0:
                signals.stop.wait(args.start_delay)
            if signals.stop.is_set():
                stats = tx.stats
            else:
                spin = None if args.spin_margin_us is None else args.spin_margin_us * 1e-6
                try:
                    stats = tx.run_paced(gen, args.duration, speed=args.speed, stop_event=signals.stop,
                                         spin_margin_s=spin)
                except (dbc.DbcError, OverflowError) as err:
                    raise UsageError(f"transmission stopped: {err}") from err
        finally:
            # real time for the paced loop only: the summary and the exit (100+ ms of CPU in a
            # user-mode Linux guest) at SCHED_FIFO would hold off a DUT of the same priority
            if realtime is not None:
                realtime.restore()
            bus.shutdown()
        interrupted = signals.caught
        line = f"{PROG}: {stats.summary_line()}, seed {seed}" + (f", stopped by {interrupted}" if interrupted else "")
        print(line, file=sys.stderr)
        if args.summary:
            summary = dict(stats.to_dict(), seed=seed, layout=contract.layout, interrupted=interrupted,
                           speed=args.speed, rate_hz=config.rate_hz)
            try:
                program.write_atomic(args.summary, json.dumps(summary, indent=2) + "\n")
            except OSError as err:
                raise UsageError(f"--summary {args.summary}: cannot write: {err.strerror or err}") from err
    return signals.exit_status if interrupted else 0


def main(argv: list[str] | None = None) -> int:
    # signals first, before the heavy imports: SIGINT / SIGTERM end in one line and 130 / 143 from here on
    def body(signals: program.Signals) -> int:
        args = build_parser().parse_args(argv)
        program.silence_can_logger()
        return _run(args, signals)

    return program.run_program(PROG, body, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
