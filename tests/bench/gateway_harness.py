"""The gateway in a thread between two python-can virtual buses, for the gateway tests.

:func:`running_gateway` starts ``bench.gateway.session.run_gateway`` (the command's own code path,
flags as a namespace per side) in a thread and yields once it is forwarding (its ``on_ready``
hook: the moment the ready file is written); leaving the block sets the stop event, as a SIGINT
would, and joins the thread. :func:`drain` reads a bus until ``n`` frames came or nothing came for
``quiet_s`` (frames on the virtual bus arrive within microseconds; the quiet time only ends a
read that already has everything it will get).
"""

from __future__ import annotations

import argparse
import contextlib
import threading
from dataclasses import dataclass, field
from pathlib import Path

import can

import dbc
from bench.gateway.session import GatewayOptions, run_gateway
from bench.perf.rows import imu_signals
from bench.run.buses import unique_virtual_channel


def side(channel: str, interface: str = "virtual") -> argparse.Namespace:
    return argparse.Namespace(interface=interface, channel=channel, bitrate=None, fd=False, data_bitrate=None,
                              timing=None, bus_kwargs=None, bus_arg=[])


@dataclass
class Running:
    imu: can.BusABC  # the IMU's end of the from-bus
    ins: can.BusABC  # the INS computer's end of the to-bus
    gateway: object = None
    result: dict = field(default_factory=dict)


@contextlib.contextmanager
def running_gateway(tmp_path: Path, **options):
    """The gateway between two fresh virtual channels; yields :class:`Running` once it forwards."""
    a, b = unique_virtual_channel("gw-imu"), unique_virtual_channel("gw-ins")
    imu = can.Bus(interface="virtual", channel=a)
    ins = can.Bus(interface="virtual", channel=b)
    opts = GatewayOptions(imu_side=side(a), ins_side=side(b), **options)
    stop, ready = threading.Event(), threading.Event()
    r = Running(imu, ins)

    def on_ready(gw):
        r.gateway = gw
        ready.set()

    def body():
        try:
            r.result["status"] = run_gateway(opts, stop_event=stop, on_ready=on_ready)
        except BaseException as err:  # noqa: BLE001 - handed to the test
            r.result["error"] = err
            ready.set()

    t = threading.Thread(target=body, daemon=True)
    t.start()
    try:
        assert ready.wait(30), "the gateway did not start within 30 s"
        if "error" in r.result:
            raise r.result["error"]
        yield r
    finally:
        stop.set()
        t.join(30)
        imu.shutdown()
        ins.shutdown()
    assert not t.is_alive(), "the gateway did not stop within 30 s"


def drain(bus: can.BusABC, n: int, quiet_s: float = 0.5) -> list[can.Message]:
    out: list[can.Message] = []
    while len(out) < n:
        m = bus.recv(quiet_s)
        if m is None:
            break
        out.append(m)
    return out


def imu_samples(layout: str, samples: range, *, status_every: int = 10) -> list[list[can.Message]]:
    """The IMU's frames for ``samples`` (k from 1 as the emulator counts), one list per sample as its
    transmitter sends them: the sample's frames, then a status frame every ``status_every`` samples."""
    c = dbc.load(layout)
    enc = c.encoder()
    out = []
    status = {"TimeTag": 0, "GyroTemp": 25.0, "AccelTemp": 25.0, "WarmingUp": 0, "GyroBitFail": 0, "AccelBitFail": 0,
              "DitherRaw": 0}
    for k in samples:
        t = k / 100.0
        frames = enc.encode_stream("imu_sample", imu_signals(k), timestamp=t)
        if k % status_every == 0:
            frames += enc.encode_stream("imu_status", {**status, "TimeTag": k * 10}, timestamp=t)
        out.append(frames)
    return out


def imu_frames(layout: str, samples: range, *, status_every: int = 10) -> list[can.Message]:
    """:func:`imu_samples`, one list."""
    return [f for group in imu_samples(layout, samples, status_every=status_every) for f in group]


def key(m: can.Message) -> tuple:
    """What a frame is on the wire (not when it was seen). An error frame's ID is its error class,
    which a candump log does not carry back (python-can writes one class for all): left out."""
    return (None if m.is_error_frame else m.arbitration_id, bool(m.is_extended_id), bool(m.is_error_frame),
            bool(m.is_fd), bytes(m.data))
