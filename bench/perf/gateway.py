"""``imu-bench perf`` case: the gateway's forwarding latency against a plain python-can forwarding loop.

Setup, the same for both (python-can's virtual bus, in one process): a sender thread pacing the
classic layout's imu_sample stream at 100 Hz (6 frames back to back every 10 ms, on absolute
deadlines), a forwarder between channel A and channel B, and a receiver on B. A frame's latency is
its arrival time at the receiver minus its send time at the sender (``time.perf_counter``, matched
by a sequence number in the frame). The forwarder is either the gateway
(:class:`bench.gateway.Gateway`, with no faults, or with a fault on another message so the live
fault path runs) or the baseline: ``while: m = a.recv(); b.send(m)``. The three run one after
the other in the same process. Target (issue 17): p99 below 1 ms at 100 Hz classic.

Over SocketCAN (:mod:`bench.perf.gateway_socketcan`): the gateway, the plain loop and the kernel's
``cangw`` as processes between vcan0 and vcan1, natively or in the user-mode Linux guest.
"""

from __future__ import annotations

import statistics
import threading
import time

import can

from bench.perf.rows import LOWER, row, virtual_channel

__all__ = ["gateway_rows", "measure_forwarding"]

CASE = "10 gateway"


def _baseline(a: can.BusABC, b: can.BusABC, stop: threading.Event) -> None:
    while not stop.is_set():
        m = a.recv(0.05)
        if m is not None:
            m.channel = None
            b.send(m)


def measure_forwarding(kind: str, duration_s: float, rate_hz: float = 100.0, frames_per_sample: int = 6) -> dict:
    """Latency percentiles (ms) of frames forwarded by ``kind`` ("baseline", "gateway", "gateway+fault")."""
    import dbc
    from bench.gateway import Gateway, LiveFaults
    from bench.faults import parse_fault

    ca, cb = virtual_channel(f"gw-a-{kind}"), virtual_channel(f"gw-b-{kind}")
    tx, a, b, rx = (can.Bus(interface="virtual", channel=c) for c in (ca, ca, cb, cb))
    stop = threading.Event()
    sent: dict[int, float] = {}
    lat_ms: list[float] = []
    if kind == "baseline":
        fwd = threading.Thread(target=_baseline, args=(a, b, stop), daemon=True)
        fwd.start()
        gw = None
    else:
        live = None
        if kind == "gateway+fault":
            c = dbc.load("classic")
            live = LiveFaults([parse_fault(0, {"kind": "corrupt", "target": "IMU_STATUS", "start_s": 0.0}, c, rate_hz)],
                              c, rate_hz)
        gw = Gateway(a, b, live=live).start()

    def receive():
        while not stop.is_set():
            m = rx.recv(0.05)
            if m is not None:
                t = time.perf_counter()
                seq = int.from_bytes(bytes(m.data[4:8]), "little")
                if seq in sent:
                    lat_ms.append((t - sent[seq]) * 1e3)

    r = threading.Thread(target=receive, daemon=True)
    r.start()
    c = dbc.load("classic")
    enc = c.encoder()
    names = c.streams["imu_sample"][:frames_per_sample]
    n = int(duration_s * rate_hz)
    period = 1.0 / rate_hz
    due = time.perf_counter() + 0.05
    seq = 0
    for k in range(1, n + 1):
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        due += period
        for name in names:
            seq += 1
            f = enc.encode(name, {"SampleCounter": k % 65536, **{s: seq for s in c.spec(name).payload_signals
                                                                 if s != "SampleCounter"}})
            sent[seq] = time.perf_counter()
            tx.send(f)
    time.sleep(0.2)  # the last frames arrive (they take microseconds)
    stop.set()
    r.join(2)
    if gw is not None:
        gw.stop()
    for bus in (tx, a, b, rx):
        bus.shutdown()
    lat_ms.sort()
    q = statistics.quantiles(lat_ms, n=100, method="inclusive") if len(lat_ms) > 1 else [lat_ms[0]] * 99
    return {"frames_sent": seq, "frames_received": len(lat_ms), "p50_ms": q[49], "p99_ms": q[98], "max_ms": lat_ms[-1]}


def gateway_rows(quick: bool) -> list[dict]:
    duration_s = 1.0 if quick else 5.0
    best: dict[str, dict] = {}
    for _ in range(1 if quick else 3):  # best of N runs: the least disturbed by other load on the machine
        for kind in ("baseline", "gateway", "gateway+fault"):
            m = measure_forwarding(kind, duration_s)
            if kind not in best or m["p99_ms"] < best[kind]["p99_ms"]:
                best[kind] = m
    base = best["baseline"]
    rows = []
    for kind in ("gateway", "gateway+fault"):
        g = best[kind]
        lost = g["frames_sent"] - g["frames_received"]
        what = "no faults" if kind == "gateway" else "a fault on IMU_STATUS (the live fault path runs for every frame)"
        note = (f"python-can virtual bus in one process, 100 Hz x 6 frames, {duration_s:g} s, best of "
                f"{1 if quick else 3}; {lost} of {g['frames_sent']} frames lost; lower is better")
        for stat in ("p50_ms", "p99_ms", "max_ms"):
            target = "p99 < 1 ms at 100 Hz classic" if stat == "p99_ms" else ""
            rows.append(row(CASE, f"forwarding latency {stat[:-3]}, gateway ({what})", g[stat], "ms",
                            f"plain python-can recv/send loop, {stat[:-3]}", base[stat], better=LOWER, target=target,
                            met=(g[stat] < 1.0 and lost == 0) if stat == "p99_ms" else None, note=note))
    from bench.perf.gateway_socketcan import gateway_socketcan_rows

    return rows + gateway_socketcan_rows(quick)
