"""Case 4 of ``imu-bench perf``: pacing on the real clock, the emulator's against python-can's.

100 and 400 Hz over 20 s per scheduler: the period error of the emulator's paced transmitter
(absolute deadlines, frames built before each deadline, sleep then spin) against python-can's
``send_periodic`` with a ``modifier_callback``, both sending to the same do-nothing bus that stamps
each ``send`` (:class:`StampBus`), so only the schedulers differ; the same sender without the spin
and in real-time mode (SCHED_FIFO, one CPU) in the same run. Each rate runs in a fresh child process
(:func:`pacing_child`), in rotating rounds; the CPU each costs is measured (``time.process_time``),
and the p99 and max ratios come with 95 % bootstrap intervals (:func:`bootstrap_ratio_interval`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Iterable

import can
import numpy as np

import dbc
from bench.perf.rows import LOWER, imu_signals, row
from emulator.pacing import SPIN_MARGIN_S

SPIN_MARGIN_US = SPIN_MARGIN_S * 1e6


class StampBus(can.BusABC):
    """A bus that sends nowhere and stamps ``time.perf_counter()`` at each ``send`` of one ID.

    Both schedulers under test send to it, so the stamps hold the schedulers' timing only (no
    bus, no receiver thread competing for the interpreter).
    """

    def __init__(self, frame_id: int, **kwargs):
        super().__init__(channel="perf-stamp", **kwargs)
        self.channel_info = "imu-bench perf stamp bus"
        self.frame_id = frame_id
        self.stamps: list[float] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == self.frame_id:
            self.stamps.append(time.perf_counter())

    def _recv_internal(self, timeout):
        if timeout:
            time.sleep(timeout)
        return None, False


def period_errors_s(stamps: Iterable[float], period_s: float) -> np.ndarray:
    """|actual period - nominal period| of each interval between consecutive stamps."""
    return np.abs(np.diff(np.asarray(list(stamps), dtype=float)) - period_s)


def bootstrap_ratio_interval(a: np.ndarray, b: np.ndarray, q: float, rng: np.random.Generator,
                             n: int = 2000) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of ``percentile(a, q) / percentile(b, q)`` (both resampled)."""
    ia = rng.integers(0, len(a), size=(n, len(a)))
    ib = rng.integers(0, len(b), size=(n, len(b)))
    ratios = np.percentile(a[ia], q, axis=1) / np.percentile(b[ib], q, axis=1)
    return float(np.percentile(ratios, 2.5)), float(np.percentile(ratios, 97.5))


SCHEDULERS = ("ours", "ours_no_spin", "ours_rt", "theirs")
"""The schedulers case 4 compares, in one child process per rate: the emulator's paced transmitter
as shipped (frames built before the deadline, sleep then spin ``SPIN_MARGIN_S``), the same without
the spin (``spin_margin_s=0``: the cost and the gain of the spin), the same in real-time mode
(SCHED_FIFO and one CPU, :func:`dbc.program.enter_realtime`, where permitted), and python-can's
``send_periodic``."""
P99_TARGET_RATIO = 1.0 / 3.0  # issue 19: p99 <= 1/3 of python-can's; max <= python-can's


def pacing_child(rate_hz: int, duration_s: float, rounds: int) -> dict:
    """Period errors and CPU of each of :data:`SCHEDULERS` at ``rate_hz``, ``duration_s`` each, in
    ``rounds`` rounds whose order rotates (round i starts with scheduler i mod 4), so a change of load
    on a shared machine falls on all of them. CPU is ``time.process_time`` of the whole process (the
    python-can task's thread included) over the wall time of the run: a fraction of one core. Runs in
    a fresh child of ``imu-bench perf``: the heap and the threads left by the other cases are not part
    of any scheduler's timing."""
    import emulator
    from bench.run import wiring
    from bench.scenario import load_scenario, override
    from dbc import program

    period = 1.0 / rate_hz
    c = dbc.load("fd")  # one frame per sample (IMU_SAMPLE): a period per sample
    sample_id = c.spec("IMU_SAMPLE").frame_id
    s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate_hz, "imu.layout": "fd"})
    cfg = wiring.imu_config(s)
    gen = emulator.ImuGenerator(cfg, np.random.default_rng(s.run.seed))
    enc = c.encoder()
    k = [1]
    each = duration_s / rounds
    errors: dict[str, list[float]] = {n: [] for n in SCHEDULERS}
    cpu = {n: 0.0 for n in SCHEDULERS}
    wall = {n: 0.0 for n in SCHEDULERS}
    lateness_p99 = []
    drops = [0]
    rt_message = [""]
    rt_cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None

    def run_ours(name: str, spin_margin_s=None, realtime: bool = False):
        bus = StampBus(sample_id)
        rt = program.enter_realtime(rt_cpu) if realtime else None
        try:
            if rt is not None:
                rt_message[0] = rt.message
            tx = emulator.Transmitter(bus, c, cfg)
            st = tx.run_paced(gen, each, speed=1.0, spin_margin_s=spin_margin_s)  # due = start + n * period
            lateness_p99.append(st.lateness_p99_s)
            drops[0] += st.tx_drops
            errors[name].extend(period_errors_s(bus.stamps, period).tolist())
        finally:
            if rt is not None:
                rt.restore()  # before python-can's round: a thread started later would inherit SCHED_FIFO
            bus.shutdown()

    def run_theirs(name: str):
        bus = StampBus(sample_id)

        def modifier(msg: can.Message) -> None:  # live counters: what a user needs for an IMU
            k[0] += 1
            msg.data = bytearray(enc.encode_bytes("IMU_SAMPLE", imu_signals(k[0])))

        try:
            task = bus.send_periodic(enc.encode("IMU_SAMPLE", imu_signals(k[0])), period, duration=each,
                                     modifier_callback=modifier)
            time.sleep(each + 0.1)
            task.stop()
            errors[name].extend(period_errors_s(bus.stamps, period).tolist())
        finally:
            bus.shutdown()

    runs = {"ours": lambda: run_ours("ours"), "ours_no_spin": lambda: run_ours("ours_no_spin", 0.0),
            "ours_rt": lambda: run_ours("ours_rt", realtime=True), "theirs": lambda: run_theirs("theirs")}
    for i in range(rounds):
        for j in range(len(SCHEDULERS)):
            name = SCHEDULERS[(i + j) % len(SCHEDULERS)]
            c0, w0 = time.process_time(), time.perf_counter()
            runs[name]()
            cpu[name] += time.process_time() - c0
            wall[name] += time.perf_counter() - w0
    return {"errors": errors, "cpu_core": {n: cpu[n] / wall[n] for n in SCHEDULERS},
            "lateness_p99_s": max(lateness_p99), "drops": drops[0], "rt_message": rt_message[0]}


def _pct_us(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) * 1e6


def pacing_rows(quick: bool) -> list[dict]:
    # quick (a smoke test: every row printed, no target judged): 0.5 s per scheduler in one round,
    # still 49 periods at 100 Hz and 199 at 400 Hz per scheduler, enough for each percentile and
    # bootstrap interval to be a real figure; the rotating rounds only matter when a target is judged
    duration, rounds = (0.5, 1) if quick else (20.0, 10)
    rows = []
    for rate in (100, 400):
        code = ("import json\nfrom bench.perf.pacing import pacing_child\n"
                f"print(json.dumps(pacing_child({rate}, {duration!r}, {rounds})))\n")
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
        if p.returncode != 0:
            last = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit status {p.returncode}"
            raise RuntimeError(f"pacing run at {rate} Hz failed: {last}")
        r = json.loads(p.stdout.strip().splitlines()[-1])
        rows.extend(_rate_rows(rate, duration, rounds, r, quick))
    return rows


def _rate_rows(rate: int, duration: float, rounds: int, r: dict, quick: bool) -> list[dict]:
    e = {n: np.asarray(v) for n, v in r["errors"].items()}
    ours, theirs, nospin, rt = e["ours"], e["theirs"], e["ours_no_spin"], e["ours_rt"]
    cpu = r["cpu_core"]
    rng = np.random.default_rng(rate)
    lo, hi = bootstrap_ratio_interval(ours, theirs, 99.0, rng)
    mlo, mhi = bootstrap_ratio_interval(ours, theirs, 100.0, rng)
    base = "python-can send_periodic + modifier_callback, same rate and duration"
    in_rounds = f"{rounds} rotating rounds" if rounds > 1 else "one round"
    what = f"{rate} Hz, {duration:g} s per scheduler in {in_rounds} ({len(ours)} and {len(theirs)} periods)"
    cpu_note = (f"CPU: {cpu['ours']:.3f} core (python-can {cpu['theirs']:.3f}, ours without the spin "
                f"{cpu['ours_no_spin']:.3f}: the {SPIN_MARGIN_US:g} us spin costs {cpu['ours'] - cpu['ours_no_spin']:.3f} core)")
    judged = not quick
    p99_o, p99_t = _pct_us(ours, 99), _pct_us(theirs, 99)
    max_o, max_t = _pct_us(ours, 100), _pct_us(theirs, 100)
    rows = [
        row("4 pacing", f"{rate} Hz period error p50, {duration:g} s", _pct_us(ours, 50), "us", base,
            _pct_us(theirs, 50), better=LOWER,
            note=f"{what}; emulator lateness p99 {r['lateness_p99_s'] * 1e6:.0f} us, {r['drops']} drops"),
        row("4 pacing", f"{rate} Hz period error p99, {duration:g} s", p99_o, "us", base, p99_t, better=LOWER,
            target="<= 1/3 of python-can's", met=(p99_o <= P99_TARGET_RATIO * p99_t) if judged else None,
            note=(f"95 % bootstrap interval of the p99 ratio {lo:.2f} .. {hi:.2f} "
                  f"({'all of it' if hi <= P99_TARGET_RATIO else 'not all of it'} below 1/3); {cpu_note}")),
        row("4 pacing", f"{rate} Hz period error max, {duration:g} s", max_o, "us", base, max_t, better=LOWER,
            target="<= python-can's", met=(max_o <= max_t) if judged else None,
            note=f"95 % bootstrap interval of the max ratio {mlo:.2f} .. {mhi:.2f} (a maximum is one period)"),
        row("4 pacing", f"{rate} Hz CPU of the paced sender", cpu["ours"], "core", base + " (its thread)",
            cpu["theirs"], better=LOWER,
            note=f"time.process_time / wall time of each scheduler's runs; {cpu_note}"),
        row("4 pacing", f"{rate} Hz period error p99 without the spin (frames built first)", _pct_us(nospin, 99), "us",
            base, p99_t, better=LOWER,
            note=(f"spin_margin_s=0; max {_pct_us(nospin, 100):.0f} us; CPU {cpu['ours_no_spin']:.3f} core; "
                  f"the shipped sender (with the spin): p99 {p99_o:.0f} us")),
    ]
    granted = "SCHED_FIFO priority" in r["rt_message"]
    rt_note = f"{r['rt_message'] or 'real-time mode not run'}; CPU {cpu['ours_rt']:.3f} core"
    if not granted:
        rt_note = f"REFUSED, so these figures are without it: {rt_note}"
    for q, label in ((99, "p99"), (100, "max")):
        rlo, rhi = bootstrap_ratio_interval(rt, ours, float(q), rng)
        rows.append(row("4 pacing", f"{rate} Hz period error {label}, real-time mode (--realtime)", _pct_us(rt, q),
                         "us", "the same sender without real-time mode, same run", _pct_us(ours, q), better=LOWER,
                         note=(f"{rt_note}; python-can {_pct_us(theirs, q):.0f} us; 95 % bootstrap interval of the "
                               f"ratio {rlo:.2f} .. {rhi:.2f}")))
    return rows
