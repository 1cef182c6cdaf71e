"""`imu-bench gateway`: forward between the IMU's bus and the INS computer's, faults on the way.

Every check is made before the first frame is forwarded (one line, exit status 2): the fault
file or scenario against the DBC, the trigger, the two buses (the same channel on both sides is
refused; a bus that cannot be opened names interface and channel), the record directory, the
ready file. While forwarding, a bus error is counted and reported, never a traceback. SIGINT /
SIGTERM stop it cleanly: the record is complete, the summary printed, exit status 130 / 143.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "gateway"
HELP = ("forward every frame between the IMU's bus and the INS computer's, injecting [[faults]] into the "
        "IMU's frames on the way (a fault-injecting CAN gateway; docs/gateway.md)")
FLAGS = {"duration_s": "--duration", "rate_hz": "--rate"}
SIDES = (("from", "the IMU's bus (its frames get the faults)"), ("to", "the INS computer's bus"))


class _Side:
    """Stands in for the parser while python-can adds one side's bus flags (``prefix``): any
    interface name (a plugin's too), ``--from`` / ``--to`` as the channel flag's short form."""

    def __init__(self, parser: argparse.ArgumentParser, prefix: str, title: str):
        self.parser, self.prefix, self.title, self.group = parser, prefix, title, None

    def add_argument_group(self, *args, **kw) -> "_Side":
        self.group = self.parser.add_argument_group(f"{self.prefix} side: {self.title}")
        return self

    def add_argument(self, *flags, **kw):
        dest = kw.get("dest", "")
        if kw.get("choices") is not None:
            kw.pop("choices")
        if dest == f"{self.prefix}_channel":
            flags = (f"--{self.prefix}", *flags)
            kw.update(default=None, metavar="CHANNEL", help=f"channel of {self.title}, e.g. can0, vcan0 "
                      "(default: python-can's configuration)")
        elif dest == f"{self.prefix}_interface":
            kw.update(default=None, metavar="INTERFACE", help="python-can interface, e.g. socketcan, virtual, pcan "
                      "(default: python-can's configuration)")
        elif dest.endswith(("_bitrate", "_data_bitrate", "_timing", "_bus_kwargs")):
            kw["default"] = None
        elif dest.endswith("_fd"):
            kw["default"] = False
        return self.group.add_argument(*flags, **kw)


def add_arguments(p: argparse.ArgumentParser) -> None:
    import can.cli

    from dbc import program

    for prefix, title in SIDES:
        side = _Side(p, prefix, title)
        can.cli.add_bus_arguments(side, prefix=prefix)
        side.group.add_argument(f"--{prefix}-bus-arg", action="append", default=[], metavar="KEY=VALUE",
                                help="extra keyword argument for this side's can.Bus (repeatable)")
    program.add_layout_arguments(p, dbc_file=True)
    what = p.add_mutually_exclusive_group()
    what.add_argument("--faults", type=Path, default=None, metavar="FILE",
                      help="fault file (TOML: [[faults]] tables, optional [trigger], seed, rate_hz; docs/gateway.md)")
    what.add_argument("--scenario", default=None, metavar="S",
                      help="take the [[faults]], rate and seed of this scenario (file or shipped name)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="the IMU's sample rate (default: the fault file's rate_hz, the scenario's, else the DBC's)")
    p.add_argument("--record", type=Path, default=None, metavar="DIR",
                   help="record both sides (from.log, to.log) and what the faults changed (manifest.json) in "
                        "this new or empty directory")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds (default: until SIGINT / SIGTERM)")
    p.add_argument("--ready-file", type=Path, default=None, metavar="FILE",
                   help="write this file (atomically, holding the process id) once both buses are open and "
                        "frames are forwarded")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE",
                   help="write the summary (frames, bus errors, latency, faults) as JSON to this file at the end")
    program.add_realtime_arguments(p)
    p.add_argument("--kernel", action="store_true",
                   help="print the Linux kernel CAN gateway (cangw) rules for these faults instead of forwarding; "
                        "a kind the kernel cannot do is refused with the reason")


def _side_namespace(args, prefix: str) -> argparse.Namespace:
    return argparse.Namespace(**{k: getattr(args, f"{prefix}_{k}", None) for k in
                                 ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "bus_kwargs")},
                              bus_arg=getattr(args, f"{prefix}_bus_arg", None) or [])


def run(args) -> int:
    from bench.gateway.session import GatewayOptions, run_gateway

    import math

    from bench.errors import InputError

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a finite number of seconds > 0, got {args.duration}")
    if args.cpu is not None and not args.realtime:
        raise InputError(f"--cpu {args.cpu} needs --realtime")
    if args.rate is not None and not (math.isfinite(args.rate) and 0 < args.rate <= 100000):
        raise InputError(f"--rate must be a sample rate in (0, 100000] Hz, got {args.rate}")
    opts = GatewayOptions(imu_side=_side_namespace(args, "from"), ins_side=_side_namespace(args, "to"),
                          layout=args.layout, dbc=args.dbc, faults=args.faults, scenario=args.scenario,
                          rate_hz=args.rate, record=args.record, duration_s=args.duration,
                          ready_file=args.ready_file, summary=args.summary, kernel=args.kernel,
                          realtime=args.realtime, cpu=args.cpu)
    return run_gateway(opts)
