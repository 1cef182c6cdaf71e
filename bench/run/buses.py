"""Buses for a run: where a bus is (:class:`BusSpec`), opening it, and handing it to a child process.

The flags are python-can's own, through :mod:`dbc.program` (the toolkit the three programs
share): ``-i -c -b --fd --data-bitrate --timing --bus-kwargs`` and ``--bus-arg KEY=VALUE``.
Where they are omitted python-can's configuration file and environment variables
(CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, ~/.canrc) decide, exactly as in python-can's tools.
:meth:`BusSpec.cli_args` gives every option back as those flags, so ``imu-emulator`` and
``dut-shim`` open the very bus the bench opened (tests/dbc/test_program.py parses them back).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dbc import program
from bench.errors import BusError, InputError

if TYPE_CHECKING:  # python-can is imported where a bus is resolved or opened: the parsers stay light
    import can


def add_bus_arguments(p: argparse.ArgumentParser, *, default_interface: str | None = None) -> None:
    """python-can's bus flags (see :func:`dbc.program.add_bus_arguments`)."""
    program.add_bus_arguments(p, default_interface=default_interface)


@dataclass(frozen=True)
class BusSpec:
    """Where a bus is: enough to open it here or to hand to another process."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    data_bitrate: int | None = None
    fd: bool = False
    extra: dict = field(default_factory=dict)
    timing: object | None = None  # can.BitTiming / can.BitTimingFd (--timing)

    @classmethod
    def from_args(cls, args, fd: bool = False) -> "BusSpec":
        """The bus the flags name; ``fd`` (the layout's frames are FD) adds CAN FD mode to ``--fd``."""
        try:
            extra = program.bus_extra(args)
        except program.UsageError as err:
            raise InputError(str(err)) from err
        return cls(getattr(args, "interface", None), getattr(args, "channel", None), getattr(args, "bitrate", None),
                   getattr(args, "data_bitrate", None), bool(fd or getattr(args, "fd", False)), extra,
                   getattr(args, "timing", None))

    def resolved(self) -> "BusSpec":
        """Fill interface and channel from python-can's configuration where omitted."""
        if self.interface and self.channel is not None:
            return self
        import can

        try:
            cfg = can.util.load_config(config={k: v for k, v in (("interface", self.interface), ("channel", self.channel)) if v})
        except (can.CanInterfaceNotImplementedError, ValueError, KeyError) as err:
            raise BusError(f"interface: {err}") from err
        return BusSpec(cfg.get("interface"), self.channel if self.channel is not None else cfg.get("channel"),
                       self.bitrate or cfg.get("bitrate"), self.data_bitrate or cfg.get("data_bitrate"), self.fd,
                       self.extra, self.timing)

    def bus_kwargs(self) -> dict:
        """What the bus is created with (the same as :func:`dbc.program.bus_kwargs` of :meth:`cli_args`)."""
        ns = argparse.Namespace(interface=self.interface, channel=self.channel, bitrate=self.bitrate,
                                data_bitrate=self.data_bitrate, fd=self.fd, timing=self.timing,
                                bus_kwargs=dict(self.extra), bus_arg=[])
        return program.bus_kwargs(ns)

    def cli_args(self) -> list[str]:
        """The same bus as python-can flags, for a child process: every option, extra arguments too."""
        out = []
        if self.interface:
            out += ["-i", str(self.interface)]
        if self.channel is not None:
            out += ["-c", str(self.channel)]
        if self.bitrate:
            out += ["-b", str(self.bitrate)]
        if self.fd:
            out += ["--fd"]
        if self.data_bitrate:
            out += ["--data-bitrate", str(self.data_bitrate)]
        if self.timing is not None:
            out += program.timing_args(self.timing)
        for key, value in self.extra.items():
            out += ["--bus-arg", f"{key}={value}"]
        return out

    def describe(self) -> str:
        return f"{self.interface or '(config)'}:{self.channel if self.channel is not None else '(config)'}"


def open_bus(spec: BusSpec, **kwargs) -> can.BusABC:
    """can.Bus for the spec; a bus that cannot be opened raises BusError naming interface and channel.
    On SocketCAN its socket gets the large receive buffer of the bench's own reader
    (:func:`large_receive_buffer`)."""
    try:
        bus = program.open_bus(spec.bus_kwargs(), **kwargs)
    except program.BusOpenError as err:
        raise BusError(str(err)) from err
    large_receive_buffer(bus)
    return bus


def large_receive_buffer(bus, rcvbuf_bytes: int | None = None) -> int | None:
    """Enlarge a python-can SocketCAN bus's receive buffer (``SO_RCVBUFFORCE`` as root, past
    ``net.core.rmem_max``, else ``SO_RCVBUF``) to the drop-counting reader's: the kernel's default
    holds a few hundred frames, which a reader starved of CPU for a fraction of a second (the
    gateway's forwarding threads in a one-CPU guest) loses. Returns the size granted, None for a
    bus without a socket (other interfaces)."""
    import socket

    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket) or sock.family != getattr(socket, "AF_CAN", None):
        return None
    from bench.run.rx_socketcan import DEFAULT_RCVBUF_BYTES, SO_RCVBUFFORCE

    n = int(rcvbuf_bytes or DEFAULT_RCVBUF_BYTES)
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, n)
    except OSError:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, n)
        except OSError:
            pass
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def open_recording_bus(spec: BusSpec):
    """The bus the bench records from. On SocketCAN the bench's own drop-counting reader
    (bench.run.rx_socketcan: kernel receive-queue drops counted, a large receive buffer), which has
    ``rx_dropped_frames``; elsewhere python-can's bus, where drops cannot be told (None)."""
    if spec.interface != "socketcan" or spec.channel is None or spec.extra or spec.timing is not None:
        return open_bus(spec)
    from bench.run.rx_socketcan import DropCountingReader

    try:
        return DropCountingReader(str(spec.channel), fd=spec.fd)
    except OSError as err:
        raise BusError(f"cannot open CAN bus, interface 'socketcan' channel {spec.channel!r}: "
                       f"{program.reason(err)}") from err


def rx_dropped_frames(bus) -> int | None:
    """Frames the receiving side lost before the bench read them; None when the interface cannot tell."""
    n = getattr(bus, "rx_dropped_frames", None)
    return None if n is None else int(n)


def unique_virtual_channel(prefix: str = "imu-bench") -> str:
    return f"{prefix}-{os.getpid()}-{id(object())}"
