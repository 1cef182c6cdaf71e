"""What each of the three programs does at its edges (``imu-bench``, ``imu-emulator``, ``dut-shim``).

Standard library only at import: a program imports this and installs its signal handlers
before python-can, cantools and numpy are loaded (python-can comes with the bus flags).

- **Bus flags** are python-can's own (:func:`can.cli.add_bus_arguments`, python-can >= 4.6):
  ``-i -c -b --fd --data-bitrate --timing --bus-kwargs``, plus ``--bus-arg KEY=VALUE``
  (repeatable, like ``--bus-kwargs``). ``-i`` takes any name (a plugin's too): an unknown one is
  the one-line "cannot open" error. Omitted flags are filled by python-can's configuration
  (``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE``, ``~/.canrc``...), as in its own tools.
- :func:`bus_kwargs`: the parsed flags -> the bus's keyword arguments; :func:`open_bus` creates
  it through :func:`can.cli.create_bus_from_namespace`, or raises :class:`BusOpenError` (one line
  naming interface and channel).
- **Layout**, one rule for every program: ``--layout`` (or a ``--dbc`` file's), else ``fd`` with
  ``--fd``, else ``classic``; CAN FD mode with ``--fd`` or when the layout's frames are FD.
- :func:`write_atomic` (temporary file in the same directory, fsync, ``os.replace``) for ready
  files and summaries: a reader never sees half a file, a failed write leaves no temporary.
- :class:`Signals`: SIGINT / SIGTERM from ``main()``'s first line raise :class:`Interrupted`
  (one line, 130 / 143), or inside :meth:`Signals.deferred` only set ``caught`` and ``stop``.
- :func:`silence_can_logger`: python-can's warning before a bus error; the error is our line.
- :func:`add_realtime_arguments` (``--realtime [--cpu N]``) and :func:`enter_realtime`: SCHED_FIFO and
  CPU affinity where permitted, else one line saying what was refused and why, and on without it.
- :func:`add_version_argument`: ``--version``, the version read (:mod:`dbc.version`) only when asked for.
- :func:`run_program` (with :class:`Signals`, in :mod:`dbc.lifecycle`, re-exported here), ``main()``'s frame: a known error (:class:`UsageError`, ``dbc.DbcError``)
  or an unforeseen OSError is one line and exit status 2, an interrupt one line and 130 / 143.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from dbc.lifecycle import EXIT_STATUS, Interrupted, Signals, UsageError, one_line, run_program, say  # noqa: F401
from dbc.version import add_version_argument  # noqa: F401 - the programs' --version

LAYOUTS = ("classic", "fd")  # the shipped layouts (dbc.contract.LAYOUTS; a test keeps them equal)
BUS_FLAGS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")
"""The namespace attributes python-can's ``create_bus_from_namespace`` reads (besides ``bus_kwargs``)."""


class BusOpenError(UsageError):
    """A bus that cannot be opened: names the interface and the channel, and the reason in one line."""


class Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line with exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def positive_int(flag: str) -> Callable[[str], int]:
    """An argparse type: an integer > 0, else "FLAG must be a positive integer, got 'TEXT'"."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a positive integer, got {text!r}") from None
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{flag} must be a positive integer, got {text!r}")
        return v

    return parse


class _Adjusted:
    """Stands in for the parser while python-can adds its group, adjusting each flag by its
    destination (free -i, typed bit rates, defaults that keep every attribute present)."""

    def __init__(self, parser: argparse.ArgumentParser, adjust: dict[str, dict]):
        self.parser, self.adjust, self.group = parser, adjust, None

    def add_argument_group(self, *args, **kw) -> "_Adjusted":
        self.group = self.parser.add_argument_group(*args, **kw)
        return self

    def add_argument(self, *flags, **kw):
        kw.update(self.adjust.get(kw.get("dest"), {}))
        if kw.get("choices") is None:
            kw.pop("choices", None)
        return self.group.add_argument(*flags, **kw)


def add_bus_arguments(parser: argparse.ArgumentParser, *, default_interface: str | None = None) -> None:
    """python-can's bus flags (:func:`can.cli.add_bus_arguments`) and ``--bus-arg KEY=VALUE``.

    Every attribute is present after parsing (None / False / [] when omitted), so code can read
    ``args.channel``; :func:`bus_kwargs` drops the omitted ones so python-can's configuration fills them.
    """
    import can.cli

    adjust = {
        "interface": {"choices": None, "default": default_interface, "metavar": "INTERFACE",
                      "help": "python-can interface, e.g. virtual, socketcan, pcan, kvaser, vector "
                              "(default: python-can's configuration)"},
        "channel": {"default": None, "help": "channel, e.g. vcan0, can0, PCAN_USBBUS1 (default: python-can's configuration)"},
        "bitrate": {"type": positive_int("--bitrate"), "default": None, "help": "nominal bit rate, bit/s"},
        "data_bitrate": {"type": positive_int("--data-bitrate"), "default": None,
                         "help": "CAN FD data-phase bit rate, bit/s (used in CAN FD mode)"},
        "fd": {"default": False, "help": "open the bus in CAN FD mode (also when the layout's frames are CAN FD)"},
        "timing": {"default": None},
        "bus_kwargs": {"default": None},
    }
    group = _Adjusted(parser, adjust)
    can.cli.add_bus_arguments(
        group, group_title="CAN bus (python-can's flags; omitted ones come from python-can's config and environment)")
    group.add_argument("--bus-arg", action="append", default=[], metavar="KEY=VALUE",
                       help="extra keyword argument for can.Bus (repeatable; like --bus-kwargs)")


def parse_bus_args(items: Iterable[str]) -> dict[str, Any]:
    """``--bus-arg KEY=VALUE`` items as keyword arguments; values cast like python-can's config
    (``"500"`` -> 500, ``"true"`` -> True), which ``can.Bus`` would do to a string anyway."""
    from can.util import cast_from_string

    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--bus-arg must be KEY=VALUE, got {item!r}")
        out[key] = cast_from_string(value)
    return out


def bus_extra(ns: argparse.Namespace) -> dict[str, Any]:
    """The extra keyword arguments for the bus: ``--bus-kwargs`` and then ``--bus-arg`` (later wins)."""
    return {**(getattr(ns, "bus_kwargs", None) or {}), **parse_bus_args(getattr(ns, "bus_arg", None) or ())}


def bus_kwargs(ns: argparse.Namespace, *, fd: bool = False) -> dict[str, Any]:
    """What the bus is created with from the parsed flags: the given ones only (python-can's
    configuration fills the rest), ``fd=True`` with ``--fd`` or when ``fd`` (the layout) says so,
    the data bit rate only in CAN FD mode, then every extra keyword argument."""
    kw: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "timing"):
        value = getattr(ns, key, None)
        if value is not None and value != "":
            kw[key] = value
    if fd or getattr(ns, "fd", False):
        kw["fd"] = True
        if getattr(ns, "data_bitrate", None) is not None:
            kw["data_bitrate"] = ns.data_bitrate
    kw.update(bus_extra(ns))
    return kw


def timing_args(timing) -> list[str]:
    """A ``can.BitTiming`` / ``can.BitTimingFd`` as ``--timing KEY=VALUE ...`` (what the flag parses back)."""
    return ["--timing", *(f"{k}={int(v)}" for k, v in dict(timing).items())]


def describe_bus(kw: dict) -> str:
    return f"interface {kw.get('interface', '(from config)')!r} channel {kw.get('channel', '(from config)')!r}"


def reason(err: BaseException) -> str:
    """A bus error's reason in one line."""
    if isinstance(err, OSError) and err.errno == 19:
        return "no such device"
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


def open_bus(kwargs: dict[str, Any], **overrides):
    """``can.Bus`` through :func:`can.cli.create_bus_from_namespace` (its defaults, python-can's
    configuration for what ``kwargs`` omits); ``overrides`` are the program's own (filters...)."""
    import can.cli

    ns = argparse.Namespace(**{k: v for k, v in kwargs.items() if k in BUS_FLAGS},
                            bus_kwargs={k: v for k, v in kwargs.items() if k not in BUS_FLAGS})
    try:
        return can.cli.create_bus_from_namespace(ns, **overrides)
    except argparse.ArgumentError as err:  # python-can wraps whatever the interface raised
        cause = err.__cause__ if err.__cause__ is not None else err
        raise BusOpenError(f"cannot open CAN bus, {describe_bus(kwargs)}: {reason(cause)}") from cause


def configured_bitrates(kwargs: dict[str, Any]) -> tuple[int | None, int | None]:
    """(nominal, data) bit rate the bus will be opened with: the flags' own, else python-can's
    configuration (``CAN_BITRATE``, ``~/.canrc``...); None where neither gives one. The data bit rate
    only in CAN FD mode."""
    cfg = dict(kwargs)
    if "bitrate" not in cfg or (cfg.get("fd") and "data_bitrate" not in cfg):
        try:
            import can.util

            cfg = {**can.util.load_config(config=dict(kwargs)), **kwargs}
        except Exception:  # noqa: BLE001 - an unreadable configuration is the bus opening's error, not this one's
            pass
    bitrate = cfg.get("bitrate")
    data = cfg.get("data_bitrate") if cfg.get("fd") else None
    return (int(bitrate) if bitrate else None), (int(data) if data else None)


def silence_can_logger() -> None:
    """python-can logs a warning before raising on a bus it cannot open: the raised error is our one line."""
    log = logging.getLogger("can")
    if not any(isinstance(h, logging.NullHandler) for h in log.handlers):
        log.addHandler(logging.NullHandler())
    log.propagate = False


def add_layout_arguments(parser: argparse.ArgumentParser, *, dbc_file: bool = False) -> None:
    """``--layout classic|fd`` (default: fd with --fd, else classic) and, for a program that takes one, ``--dbc FILE``."""
    parser.add_argument("--layout", choices=LAYOUTS, default=None,
                        help="shipped wire contract layout (default: fd with --fd, else classic)")
    if dbc_file:
        parser.add_argument("--dbc", default=None, metavar="FILE",
                            help="use this DBC file instead of a shipped layout (its frames decide CAN FD)")


def layout_name(ns: argparse.Namespace) -> str:
    """The shipped layout the flags ask for: ``--layout``, else fd with ``--fd``, else classic."""
    return ns.layout or ("fd" if getattr(ns, "fd", False) else "classic")


def load_contract(ns: argparse.Namespace):
    """The contract the flags ask for (``--dbc`` file, else :func:`layout_name`); raises dbc.DbcError."""
    import dbc

    path = getattr(ns, "dbc", None)
    return dbc.load_file(path) if path else dbc.load(layout_name(ns))


def bus_is_fd(ns: argparse.Namespace, contract) -> bool:
    """CAN FD mode: with ``--fd``, or when the contract's frames are CAN FD."""
    return bool(getattr(ns, "fd", False)) or bool(contract.is_fd)


def write_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file in the same directory, fsync, os.replace."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_ready_file(path: str | os.PathLike, text: str, *, flag: str = "--ready-file") -> None:
    """The ready file (the bus is open, the signals handled), atomically; UsageError if it cannot be written."""
    try:
        write_atomic(path, text if text.endswith("\n") else text + "\n")
    except OSError as err:
        raise UsageError(f"{flag} {path}: cannot write: {err.strerror or err}") from err


def finite_number(flag: str, *, minimum: float, inclusive: bool) -> Callable[[str], float]:
    """An argparse type: a finite number > (or >=) ``minimum``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and (v >= minimum if inclusive else v > minimum)):
            raise argparse.ArgumentTypeError(f"{flag} must be {'>=' if inclusive else '>'} {minimum:g}, got {text!r}")
        return v

    return parse


# -- real-time mode (``--realtime [--cpu N]``) ---------------------------------------------------

RT_PRIORITY = 10
"""SCHED_FIFO priority of ``--realtime``: above every normal (SCHED_OTHER) task, below the kernel's
own real-time threads (interrupt threads at 50, the watchdog at 99), so a spinning sender cannot
starve them."""


@dataclass(frozen=True)
class Realtime:
    """What :func:`enter_realtime` did: ``fifo`` (SCHED_FIFO granted), ``cpu`` (pinned to it, or None),
    ``message`` (one line for stderr), and what to put back (:meth:`restore`)."""

    fifo: bool
    cpu: int | None
    message: str
    previous: tuple = ()

    def restore(self) -> None:
        """Back to the scheduling policy and CPUs before :func:`enter_realtime` (the calling thread)."""
        if not self.previous:
            return
        policy, priority, cpus = self.previous
        with contextlib.suppress(OSError):
            if self.fifo:
                os.sched_setscheduler(0, policy, os.sched_param(priority))
            if self.cpu is not None:
                os.sched_setaffinity(0, cpus)


def add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """``--realtime`` (SCHED_FIFO where permitted) and ``--cpu N`` (pin to CPU N, with --realtime)."""
    parser.add_argument("--realtime", action="store_true",
                        help=f"real-time mode: SCHED_FIFO priority {RT_PRIORITY} where permitted (root or "
                             "CAP_SYS_NICE), else a one-line message and on without it")
    parser.add_argument("--cpu", type=_cpu_number, default=None, metavar="N",
                        help="with --realtime: pin to CPU N (one of this process's CPUs)")


def _cpu_number(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cpu must be a CPU number (an integer >= 0), got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"--cpu must be a CPU number (an integer >= 0), got {text!r}")
    return v


def _errno_name(err: OSError) -> str:
    import errno

    return errno.errorcode.get(err.errno or 0, str(err.errno))


def enter_realtime(cpu: int | None = None, priority: int = RT_PRIORITY) -> Realtime:
    """Real-time mode for the calling thread (and the threads it starts later): SCHED_FIFO at
    ``priority`` and, with ``cpu``, affinity to that CPU, each where permitted. A refusal is not an
    error: :attr:`Realtime.message` says what was refused and why, in one line, and the program goes
    on without it. A ``cpu`` this process may not run on is a :class:`UsageError` (a bad value)."""
    if not (hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")):
        return Realtime(False, None, "real-time mode: SCHED_FIFO is not available on this system; continuing without")
    cpus = os.sched_getaffinity(0)
    if cpu is not None and cpu not in cpus:
        raise UsageError(f"--cpu must be one of this process's CPUs ({', '.join(map(str, sorted(cpus)))}), got {cpu}")
    previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, cpus)
    parts, refused = [], []
    fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
        parts.append(f"SCHED_FIFO priority {priority}")
    except OSError as err:
        hint = ": run as root or grant CAP_SYS_NICE" if err.errno == 1 else f": {err.strerror}"
        refused.append(f"SCHED_FIFO refused ({_errno_name(err)}){hint}")
    pinned = None
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            pinned = cpu
            parts.append(f"pinned to CPU {cpu}")
        except OSError as err:
            refused.append(f"CPU {cpu} refused ({_errno_name(err)}): {err.strerror}")
    if refused:
        message = "real-time mode: " + "; ".join(refused) + "; continuing without" + (
            f" (granted: {', '.join(parts)})" if parts else "")
    else:
        message = "real-time mode: " + ", ".join(parts)
    return Realtime(fifo, pinned, message, previous)
