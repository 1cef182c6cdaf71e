"""The gateway's forwarding latency over SocketCAN: three forwarders between vcan0 and vcan1.

In one session of :mod:`bench.socketcan.session` (native vcan, or the user-mode Linux guest), one
after the other, each forwarder as its own process between the two channels:

- ``imu-bench gateway`` (no faults);
- the baseline: a plain python-can ``recv``/``send`` loop (``python -m bench.perf.gateway_socketcan loop``);
- the kernel's CAN gateway, ``cangw -A -s vcan0 -d vcan1 -e`` (where ``cangw`` and can-gw exist).

The probe (``python -m bench.perf.gateway_socketcan probe``) sends the classic imu_sample stream at
100 Hz (6 frames back to back every 10 ms, absolute deadlines) on vcan0; ``candump -L vcan0 vcan1``
stamps every frame on both channels in the kernel, and a frame's latency is its time on vcan1
minus its time on vcan0 (matched by ID and data: a sequence number in each frame). No Python
receiver is in the measurement; each forwarder runs twice, alternating, and its best run counts.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["gateway_socketcan_rows", "main"]

CASE = "10 gateway"


def _stats(lat_ms: list[float], sent: int) -> dict:
    lat_ms = sorted(lat_ms)
    if not lat_ms:
        return {"frames_sent": sent, "frames_received": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    q = statistics.quantiles(lat_ms, n=100, method="inclusive") if len(lat_ms) > 1 else [lat_ms[0]] * 99
    return {"frames_sent": sent, "frames_received": len(lat_ms), "p50_ms": q[49], "p99_ms": q[98], "max_ms": lat_ms[-1]}


def probe(send_ch: str, duration_s: float, layout: str = "classic", rate_hz: float = 100.0) -> dict:
    """Send the imu_sample stream of ``layout`` at ``rate_hz`` (classic: 6 frames back to back a sample),
    each frame's data unique (a sequence number in every count); returns how many were sent and how
    late the pacing ran."""
    import can

    import dbc

    c = dbc.load(layout)
    tx = can.Bus(interface="socketcan", channel=send_ch, fd=c.is_fd)
    enc = c.encoder()
    names = c.streams["imu_sample"]
    period, seq, late = 1.0 / rate_hz, 0, []
    due = time.perf_counter() + 0.1
    for k in range(1, int(duration_s * rate_hz) + 1):
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        late.append(max(0.0, time.perf_counter() - due) * 1e3)
        due += period
        for name in names:
            seq += 1
            tx.send(enc.encode(name, {"SampleCounter": k % 65536,
                                      **{s: seq for s in c.spec(name).payload_signals if s != "SampleCounter"}}))
    tx.shutdown()
    late.sort()
    return {"sent": seq, "late_p99_ms": late[int(0.99 * (len(late) - 1))], "late_max_ms": late[-1]}


def latencies(candump_text: str, a: str, b: str, sent: int) -> dict:
    """Per frame: its kernel receive time on ``b`` minus on ``a`` (``candump -L`` of both), matched by ID and data."""
    from bench.perf.socketcan import parse_candump_log

    at_a: dict[tuple[int, bytes], float] = {}
    lat_ms = []
    for ts, chan, ident, data, _fd in parse_candump_log(candump_text):
        if chan == a:
            at_a[(ident, data)] = ts
        elif chan == b and (ident, data) in at_a:
            lat_ms.append((ts - at_a[(ident, data)]) * 1e3)
    return _stats(lat_ms, sent)


def loop(from_ch: str, to_ch: str, ready: Path, fd: bool = False) -> None:
    """The baseline forwarder: recv on one channel, send on the other, until SIGINT / SIGTERM."""
    import signal

    import can

    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    a = can.Bus(interface="socketcan", channel=from_ch, fd=fd)
    b = can.Bus(interface="socketcan", channel=to_ch, fd=fd)
    ready.write_text("ready\n")
    while not stop.is_set():
        m = a.recv(0.05)
        if m is not None:
            m.channel = None
            b.send(m)
    a.shutdown()
    b.shutdown()


def _wait(path: Path, h, what: str, timeout_s: float = 120.0) -> None:
    from bench.errors import SocketCANUnavailable

    t_end = time.monotonic() + timeout_s
    while not path.exists():
        if h is not None and h.poll() is not None:
            raise SocketCANUnavailable(f"{what} ended before it was ready: {h.stderr.strip()[-300:]}")
        if time.monotonic() > t_end:
            raise SocketCANUnavailable(f"{what} was not ready within {timeout_s:.0f} s")
        time.sleep(0.01)


def _one(session, name: str, a: str, b: str, duration_s: float, work: Path, layout: str, speed: float = 1.0
         ) -> dict | str:
    """One forwarder between ``a`` and ``b``: started, the probe's frames timed by candump, stopped."""
    from bench.socketcan.session import SocketCANSession

    me = [session.python, "-m", "bench.perf.gateway_socketcan"]
    fd = layout == "fd"
    kfd = ["-X"] if fd else []
    ready = work / f"{name}.ready"
    ready.unlink(missing_ok=True)
    h = None
    if name in ("gateway", "gateway-rt"):  # gateway-rt: in real-time mode, as `imu-bench run --realtime` starts it
        h = session.spawn([session.python, "-m", "bench.cli.main", "gateway", "--from-interface", "socketcan", "--from",
                           a, "--to-interface", "socketcan", "--to", b, "--layout", layout, "--ready-file", str(ready),
                           *(["--realtime"] if name == "gateway-rt" else [])])
    elif name == "baseline":
        h = session.spawn(me + ["loop", "--from", a, "--to", b, "--ready", str(ready)] + (["--fd"] if fd else []))
    else:
        r = session.run(["cangw", "-A", "-s", a, "-d", b, "-e", *kfd], timeout_s=30)
        if r.returncode != 0:
            return f"cangw -A failed: {(r.stderr or r.stdout).strip()[-200:]}"
    try:
        if h is not None:
            _wait(ready, h, name)
        dump = session.spawn(["candump", "-L", a, b])
        time.sleep(0.5 if isinstance(session, SocketCANSession) and session.kind == "uml" else 0.1)  # candump has no ready signal
        try:
            r = session.run(me + ["probe", "--send", a, "--duration", repr(duration_s), "--layout", layout,
                                  "--rate", repr(100.0 * speed),
                                  "--out", str(work / f"{name}.json")],
                            timeout_s=duration_s + 180)
            time.sleep(0.5)  # the last frames through the forwarder
        finally:
            dump.stop(20.0)
        if r.returncode != 0:
            return f"probe failed: {r.stderr.strip()[-200:]}"
        sent = json.loads((work / f"{name}.json").read_text())
        return {**latencies(dump.stdout, a, b, sent["sent"]), "sender_late_p99_ms": sent["late_p99_ms"]}
    finally:
        if h is not None:
            h.stop(20.0)
        elif name == "kernel":
            session.run(["cangw", "-D", "-s", a, "-d", b, "-e", *kfd], timeout_s=30)


def measure(session, duration_s: float, layout: str = "classic", repeats: int = 2) -> dict[str, dict | str]:
    """{forwarder: its best run (lowest p99), or why it could not be measured}, the forwarders alternating."""
    a, b = session.channels[0], session.channels[1]
    work = Path(tempfile.mkdtemp(prefix="imu-bench-perf-gw-"))
    out: dict[str, dict | str] = {}
    try:
        for _ in range(repeats):
            for name in ("baseline", "gateway", "gateway-rt", "kernel"):
                got = _one(session, name, a, b, duration_s, work, layout)
                old = out.get(name)
                if not isinstance(old, dict) or (isinstance(got, dict) and got["p99_ms"] is not None
                                                 and (old["p99_ms"] is None or got["p99_ms"] < old["p99_ms"])):
                    out[name] = got
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def zero_loss_speed(session, layout: str, speeds, duration_s: float) -> tuple[float | None, str]:
    """The highest of the ascending ``speeds`` (x the 100 Hz stream) at which the gateway loses no frame."""
    a, b = session.channels[0], session.channels[1]
    work = Path(tempfile.mkdtemp(prefix="imu-bench-perf-gw-speed-"))
    best, why = None, ""
    try:
        for speed in speeds:
            got = _one(session, "gateway", a, b, duration_s, work, layout, speed)
            if not isinstance(got, dict) or got["frames_received"] < got["frames_sent"]:
                why = f"{speed:g}x: " + (got if isinstance(got, str) else
                                         f"{got['frames_sent'] - got['frames_received']} of {got['frames_sent']} lost")
                break
            best = speed
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return best, why


def gateway_socketcan_rows(quick: bool) -> list[dict]:
    from bench.perf.rows import row
    from bench.socketcan.host import DEFAULT_CHANNELS
    from bench.socketcan.session import SocketCANSession
    from bench.socketcan.status import detect

    st = detect()
    name = "forwarding latency over SocketCAN"
    if st.kind == "none":
        return [row(CASE, name, None, "ms", "", None, note=f"no SocketCAN provider here: {st.reason}")]
    duration_s = 2.0 if quick else 10.0
    rows = []
    with SocketCANSession(DEFAULT_CHANNELS) as s:
        where = s.kind + (f", user-mode Linux {s.guest.info.get('kernel')}, 1 CPU" if s.kind == "uml" else "")
        for layout in ("classic",) if quick else ("classic", "fd"):
            rows += _rows(measure(s, duration_s, layout), layout, where, duration_s)
        if not quick:
            speeds = (1.0, 2.0, 4.0, 8.0, 16.0) if s.kind == "uml" else (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
            for layout in ("classic", "fd"):
                best, why = zero_loss_speed(s, layout, speeds, 5.0)
                rows.append(row(CASE, f"highest zero-loss forwarding speed, imu-bench gateway ({layout}, x 100 Hz), "
                                f"{where}", best, "x 100 Hz", "", None,
                                note=f"speeds probed {', '.join(f'{v:g}' for v in speeds)}, 5 s each"
                                     + (f"; stopped at {why}" if why else "") + "; higher is better"))
    return rows


def _rows(got: dict, layout: str, where: str, duration_s: float) -> list[dict]:
    from bench.perf.rows import LOWER, row

    name = f"forwarding latency over SocketCAN ({layout}, 100 Hz)"
    base = got.get("baseline")
    rows = []
    for fwd, what in (("gateway", "imu-bench gateway (no faults)"),
                      ("gateway-rt", "imu-bench gateway --realtime (SCHED_FIFO, no faults)"),
                      ("kernel", "kernel can-gw (cangw)")):
        g = got.get(fwd)
        if not isinstance(g, dict) or not isinstance(base, dict):
            rows.append(row(CASE, f"{name}, {what}", None, "ms", "", None,
                            note=f"not measured: {g if isinstance(g, str) else base}"))
            continue
        lost = g["frames_sent"] - g["frames_received"]
        for stat in ("p50_ms", "p99_ms", "max_ms"):
            rows.append(row(CASE, f"{name} {stat[:-3]}, {what}, {where}", g[stat], "ms",
                            f"plain python-can recv/send loop process, {stat[:-3]}", base[stat], better=LOWER,
                            target="p99 < 1 ms at 100 Hz classic" if stat == "p99_ms" and layout == "classic" else "",
                            met=(g[stat] is not None and g[stat] < 1.0 and lost == 0)
                            if stat == "p99_ms" and layout == "classic" else None,
                            note=f"{g['frames_sent'] // int(100 * duration_s)} frame(s) a sample for {duration_s:g} s; "
                                 f"{lost} of {g['frames_sent']} lost (baseline {base['frames_sent'] - base['frames_received']}); "
                                 f"candump kernel timestamps; lower is better"))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.perf.gateway_socketcan")
    sub = p.add_subparsers(dest="cmd", required=True)
    pr = sub.add_parser("probe")
    pr.add_argument("--send", required=True)
    pr.add_argument("--duration", type=float, default=5.0)
    pr.add_argument("--layout", choices=("classic", "fd"), default="classic")
    pr.add_argument("--rate", type=float, default=100.0, help="samples per second")
    pr.add_argument("--out", type=Path, required=True)
    lp = sub.add_parser("loop")
    lp.add_argument("--from", dest="from_ch", required=True)
    lp.add_argument("--to", dest="to_ch", required=True)
    lp.add_argument("--ready", type=Path, required=True)
    lp.add_argument("--fd", action="store_true")
    a = p.parse_args(argv)
    if a.cmd == "probe":
        a.out.write_text(json.dumps(probe(a.send, a.duration, a.layout, a.rate)) + "\n")
    else:
        loop(a.from_ch, a.to_ch, a.ready, a.fd)
    return 0


if __name__ == "__main__":
    from dbc.engines import defer_mf4_engine

    defer_mf4_engine(sys.argv[1:])  # python-can without its MF4 engine: these probes never meet MF4
    sys.exit(main())
