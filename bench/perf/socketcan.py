"""Measuring the SocketCAN transport: frame rates without loss, frame periods.

All of it runs through a session of :mod:`bench.socketcan.session` (natively, or inside the
user-mode Linux guest), with python-can probes (``bench.socketcan.guest``) and
``candump``/``cangen`` as separate processes on one channel:

- :func:`measure_rate` / :func:`zero_loss_rate`: a paced sender and N receivers counting sequence
  numbers; the highest rate that loses nothing and keeps the pace;
- :func:`measure_cangen_periods`, :func:`measure_paced_periods`: receive
  periods (``candump -L`` kernel timestamps) of ``cangen -g``, of a python-can sender on absolute
  deadlines;
- :func:`syscall_breakdown`, :func:`syscall_costs_us`: where a paced run's time goes inside a
  user-mode Linux guest: system calls per IMU sample of each process (``strace -c``) and what
  one costs there.

The bench's own scenarios over SocketCAN and ``imu-bench perf``'s rows are
:mod:`bench.perf.socketcan_runs`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

from bench.errors import SocketCANUnavailable
from bench.socketcan.guest import first_line
from bench.socketcan.session import HostSession, SocketCANSession


@dataclasses.dataclass(frozen=True)
class RateProbe:
    """One paced burst: a sender at ``rate_hz`` and receivers counting sequence numbers."""

    rate_hz: float
    fd: bool
    sent: int
    received: tuple[int, ...]  # per receiver
    lost: tuple[int, ...]  # per receiver: sequence gaps + frames never seen
    sender_late_p99_ms: float
    sender_late_max_ms: float
    achieved_hz: float  # sent / sender wall time

    @property
    def zero_loss(self) -> bool:
        return all(n == 0 for n in self.lost) and all(r == self.sent for r in self.received)

    @property
    def sustained(self) -> bool:
        """Zero loss and the sender kept the pace (within 2 %: it shares the CPU with the receivers)."""
        return self.zero_loss and self.achieved_hz >= 0.98 * self.rate_hz

    def line(self) -> str:
        return (f"sent {self.sent} at {self.achieved_hz:.0f}/s, received {list(self.received)}, lost {list(self.lost)}, "
                f"sender late p99 {self.sender_late_p99_ms:.2f} ms, max {self.sender_late_max_ms:.2f} ms")


def measure_rate(session: HostSession, *, rate_hz: float, duration_s: float = 3.0, receivers: int = 2,
                 channel: str | None = None, fd: bool = False, data_len: int = 8, timeout_s: float = 120.0
                 ) -> RateProbe:
    """Pace ``rate_hz`` frames/s for ``duration_s`` through python-can socketcan to ``receivers``."""
    if not 1.0 <= rate_hz <= 100_000:
        raise ValueError(f"rate_hz must be in 1..100000, got {rate_hz}")
    if not 1 <= receivers <= 8:
        raise ValueError(f"receivers must be in 1..8, got {receivers}")
    channel = channel or session.channels[0]
    count = max(1, int(round(rate_hz * duration_s)))
    tmp = Path(tempfile.mkdtemp(prefix="imu-bench-rate-"))
    me = [session.python, "-m", "bench.socketcan.guest"]
    try:
        rx = []
        for i in range(receivers):
            rx.append(session.spawn(me + ["probe-recv", "--channel", channel, "--count", str(count),
                                          "--ready", str(tmp / f"ready{i}"), "--out", str(tmp / f"rx{i}.json")]
                                    + (["--fd"] if fd else [])))
        deadline = time.monotonic() + 60.0
        while not all((tmp / f"ready{i}").exists() for i in range(receivers)):
            if time.monotonic() > deadline or any(h.poll() is not None for h in rx):
                raise SocketCANUnavailable(f"rate probe receivers did not start on {channel}: "
                                           + "; ".join(first_line(h.stderr) for h in rx if h.stderr))
            time.sleep(0.01)
        tx = session.run(me + ["probe-send", "--channel", channel, "--count", str(count), "--rate", repr(rate_hz),
                               "--data-len", str(data_len), "--out", str(tmp / "tx.json")] + (["--fd"] if fd else []),
                         timeout_s=timeout_s)
        if tx.returncode != 0:
            raise SocketCANUnavailable(f"rate probe sender failed on {channel}: {first_line(tx.stderr)}")
        for h in rx:
            h.wait(timeout_s)
        sent = json.loads((tmp / "tx.json").read_text())
        got = [json.loads((tmp / f"rx{i}.json").read_text()) for i in range(receivers)]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return RateProbe(rate_hz=rate_hz, fd=fd, sent=sent["sent"], received=tuple(g["received"] for g in got),
                     lost=tuple(g["lost"] for g in got), sender_late_p99_ms=sent["late_p99_ms"],
                     sender_late_max_ms=sent["late_max_ms"], achieved_hz=sent["achieved_hz"])


def zero_loss_rate(session: HostSession, rates_hz: Sequence[float], *, duration_s: float = 3.0, receivers: int = 2,
                   fd: bool = False, channel: str | None = None, log: Callable[[RateProbe], None] | None = None
                   ) -> float | None:
    """The highest of the ascending ``rates_hz`` that is :attr:`RateProbe.sustained`; probing stops at the first
    that is not. FD probes send 64-byte frames, classic ones 8-byte frames."""
    best = None
    for rate in rates_hz:
        p = measure_rate(session, rate_hz=rate, duration_s=duration_s, receivers=receivers, fd=fd, channel=channel,
                         data_len=64 if fd else 8)
        if log is not None:
            log(p)
        if not p.sustained:
            break
        best = rate
    return best


@dataclasses.dataclass(frozen=True)
class PeriodStats:
    """Inter-arrival statistics of a periodic frame stream, from receive timestamps."""

    n: int
    nominal_ms: float
    mean_ms: float
    std_ms: float
    p50_ms: float
    p99_ms: float
    max_ms: float

    def line(self, label: str) -> str:
        return (f"{label}: n={self.n} nominal {self.nominal_ms:.3f} ms, mean {self.mean_ms:.3f}, std "
                f"{self.std_ms:.3f}, p50 {self.p50_ms:.3f}, p99 {self.p99_ms:.3f}, max {self.max_ms:.3f} ms")


def period_stats(timestamps_s: Sequence[float], nominal_ms: float) -> PeriodStats:
    ts = sorted(timestamps_s)
    if len(ts) < 3:
        raise ValueError(f"period_stats needs at least 3 timestamps, got {len(ts)}")
    d = sorted((b - a) * 1e3 for a, b in zip(ts, ts[1:]))

    def q(p: float) -> float:  # nearest-rank percentile
        return d[min(len(d) - 1, max(0, math.ceil(p * len(d)) - 1))]

    return PeriodStats(n=len(d), nominal_ms=nominal_ms, mean_ms=statistics.fmean(d), std_ms=statistics.pstdev(d),
                       p50_ms=q(0.50), p99_ms=q(0.99), max_ms=d[-1])


def parse_candump_log(text: str) -> list[tuple[float, str, int, bytes, bool]]:
    """Lines of ``candump -l``/``-L`` (``(ts) chan ID#DATA`` or ``ID##F DATA``): (t_s, chan, id, data, is_fd)."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("("):
            continue
        ts, chan, frame = line.split()[:3]
        ident, _, rest = frame.partition("#")
        is_fd = rest.startswith("#")
        data_hex = rest[2:] if is_fd else rest
        out.append((float(ts.strip("()")), chan, int(ident, 16), bytes.fromhex(data_hex), is_fd))
    return out


def measure_cangen_periods(session: HostSession, *, gap_ms: float = 10.0, count: int = 300,
                           channel: str | None = None, can_id: int = 0x7A0, timeout_s: float = 120.0
                           ) -> PeriodStats:
    """``cangen -g gap_ms`` received by ``candump -L`` (kernel receive timestamps) on one channel."""
    channel = channel or session.channels[0]
    dump = session.spawn(["candump", "-L", "-n", str(count), f"{channel},{can_id:03X}:7FF"])
    time.sleep(0.3 if isinstance(session, SocketCANSession) and session.kind == "uml" else 0.05)
    gen = session.run(["cangen", channel, "-g", repr(gap_ms), "-n", str(count), "-I", f"{can_id:03X}", "-L", "8",
                       "-D", "i"], timeout_s=timeout_s)
    if gen.returncode != 0:
        dump.kill()
        raise SocketCANUnavailable(f"cangen failed on {channel}: {first_line(gen.stderr) or gen.returncode}")
    try:
        dump.wait(10.0)
    except subprocess.TimeoutExpired:
        dump.kill()
        dump.wait(10.0)
    frames = parse_candump_log(dump.stdout)
    return period_stats([f[0] for f in frames], gap_ms)


def measure_paced_periods(session: HostSession, *, gap_ms: float = 10.0, count: int = 300,
                          channel: str | None = None, can_id: int = 0x7A1, timeout_s: float = 120.0
                          ) -> PeriodStats:
    """A python-can sender paced on absolute deadlines (``due += period``), received by ``candump -L``."""
    channel = channel or session.channels[0]
    me = [session.python, "-m", "bench.socketcan.guest"]
    dump = session.spawn(["candump", "-L", "-n", str(count), f"{channel},{can_id:03X}:7FF"])
    time.sleep(0.3 if isinstance(session, SocketCANSession) and session.kind == "uml" else 0.05)
    tx = session.run(me + ["probe-send", "--channel", channel, "--count", str(count), "--rate",
                           repr(1000.0 / gap_ms), "--id", str(can_id)], timeout_s=timeout_s)
    if tx.returncode != 0:
        dump.kill()
        raise SocketCANUnavailable(f"paced sender failed on {channel}: {first_line(tx.stderr)}")
    try:
        dump.wait(10.0)
    except subprocess.TimeoutExpired:
        dump.kill()
        dump.wait(10.0)
    return period_stats([f[0] for f in parse_candump_log(dump.stdout)], gap_ms)


_FIND_RUN = r"""
import os, sys
for p in os.listdir('/proc'):
    if p.isdigit():
        try:
            a = b' '.join(open(f'/proc/{p}/cmdline', 'rb').read().split(b'\0')).decode(errors='replace')
        except OSError:
            continue
        if int(p) != os.getpid() and sys.argv[1] in a and 'strace' not in a:
            kind = 'emulator' if 'imu-emulator' in a else 'dut' if 'dut-shim' in a else 'bench' if 'bench.cli.main' in a else ''
            if kind:
                print(p, kind)
"""


def parse_strace_summary(text: str) -> dict[str, int]:
    """``strace -c``'s table: calls per system call (the ``total`` line left out)."""
    calls: dict[str, int] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 5 and parts[0][0].isdigit() and parts[-1] != "total":
            try:
                calls[parts[-1]] = int(parts[3])
            except ValueError:
                continue
    return calls


def syscall_breakdown(session: HostSession, scenario: str, work_dir: Path, *, speed: float = 1.0,
                      window_s: float = 5.0, channel: str | None = None, imu_id: int = 0x100,
                      timeout_s: float = 600.0) -> dict:
    """System calls per IMU sample of the three processes of a paced run (emulator, DUT shim, the
    bench's recorder), counted by ``strace -c -p`` on each for ``window_s`` in the middle of a run.

    Samples in the window: lines of the bench's recording with ``imu_id`` (one frame per sample)
    that appeared meanwhile. ``strace`` slows what it traces, so the counts are per sample (what
    the code does for each), not per second. Returns ``{"samples": n, "per_sample": {process:
    {syscall: calls / n}}, "total_per_sample": {process: sum}}``; raises SocketCANUnavailable
    without strace or when the run does not start."""
    if shutil.which("strace") is None:
        raise SocketCANUnavailable("strace is not installed: no system call breakdown")
    channel = channel or session.channels[0]
    out = Path(work_dir) / f"syscall-count-{time.monotonic_ns()}"  # no "strace" in it: the finder skips tracers by that word
    out.mkdir(parents=True)
    log = out / "run" / "frames.log"
    run = session.spawn([session.python, "-m", "bench.cli.main", "run", scenario, "-i", "socketcan", "-c", channel,
                         "--speed", repr(float(speed)), "--duration", "600", "--out", str(out / "run"),
                         "--json", str(out / "result.json"), "--quiet", "--no-plot"])
    needle = f" {channel} {imu_id:03X}#".encode()

    def samples_so_far() -> int:
        try:
            return log.read_bytes().count(needle)
        except FileNotFoundError:
            return 0

    try:
        deadline = time.monotonic() + timeout_s
        while True:
            pids = dict(line.split() for line in session.run([session.python, "-c", _FIND_RUN, str(out)],
                                                              timeout_s=60).stdout.splitlines())
            if len(pids) == 3 and samples_so_far() >= 200:
                break
            if run.poll() is not None or time.monotonic() > deadline:
                raise SocketCANUnavailable(f"the run for the system call breakdown did not start within "
                                           f"{timeout_s:.0f} s (processes found: {sorted(pids.values())}, "
                                           f"{samples_so_far()} samples recorded): "
                                           f"{first_line(run.stderr) or run.returncode}")
            time.sleep(0.5)
        n0 = samples_so_far()
        tracers = {kind: session.spawn(["timeout", "-s", "INT", repr(window_s), "strace", "-c", "-p", pid])
                   for pid, kind in pids.items()}
        counts = {}
        for kind, h in tracers.items():
            h.wait(window_s + 60.0)
            counts[kind] = parse_strace_summary(h.stderr)
        n = max(1, samples_so_far() - n0)
    finally:
        run.kill()
        try:
            run.wait(30.0)
        except subprocess.TimeoutExpired:
            pass
        shutil.rmtree(out, ignore_errors=True)
    per = {k: {name: c / n for name, c in sorted(v.items(), key=lambda kv: -kv[1])} for k, v in counts.items()}
    return {"samples": n, "per_sample": per, "total_per_sample": {k: sum(v.values()) for k, v in per.items()}}


def syscall_costs_us(session: HostSession) -> dict[str, float]:
    """Microseconds per system call where the channels live (``guest probe-syscalls``)."""
    r = session.run([session.python, "-m", "bench.socketcan.guest", "probe-syscalls", "--channel",
                     session.channels[0]], timeout_s=300.0)
    if r.returncode != 0:
        raise SocketCANUnavailable(f"probe-syscalls failed: {first_line(r.stderr) or r.returncode}")
    return json.loads(r.stdout)
