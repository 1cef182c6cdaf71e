"""Helpers of the SocketCAN tier: start receivers and wait until the kernel has their sockets,
so a sender never races a receiver that is still starting (a guest Python starts in ~0.3 s);
and the host probe that picks the speed of the tier's paced runs."""

from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path


def receivers_on(session, channel: str) -> int:
    """CAN_RAW receive registrations on ``channel`` (from /proc/net/can/rcvlist_*, where it lives)."""
    r = session.run(["sh", "-c", "cat /proc/net/can/rcvlist_all /proc/net/can/rcvlist_fil"], timeout_s=30)
    assert r.returncode == 0, r.stderr
    return sum(1 for line in r.stdout.splitlines() if line.split()[:1] == [channel] and line.rstrip().endswith("raw"))


def spawn_receiver(session, argv, channel: str, *, cwd=None, timeout_s: float = 60.0):
    """Start a receiving program and return once its socket is registered on ``channel``."""
    before = receivers_on(session, channel)
    h = session.spawn(argv, cwd=cwd)
    deadline = time.monotonic() + timeout_s
    while receivers_on(session, channel) <= before:
        assert h.poll() is None, f"{argv[0]} exited ({h.returncode}): {h.stderr.strip()}"
        assert time.monotonic() < deadline, f"{argv[0]} did not open a socket on {channel} in {timeout_s} s"
        time.sleep(0.05)
    return h


def read_json(path: Path):
    return json.loads(Path(path).read_text())


# ----------------------------------------------------------------------------- the host probe
# The tier's runs go across processes paced at `speed` x real time, so the host must keep up
# with three processes (emulator, DUT shim, the bench's recorder) at that speed. How fast that
# is depends on the host and on its load at the time, so the tier measures it at the start:
# short runs of the scenario at rising speeds, stopping at the first the host could not keep.

TIER_SCENARIOS = {"classic": "paper-fig6-8", "fd": "paper-fd"}  # the tier's scenario per layout (probed)
PROBE_DURATION_S = 4.0  # IMU seconds per probe run: 3 x the paper loop's settling time (1.2 s), 40 INS outputs
PROBE_SPEEDS = {"classic": (1.0, 2.0, 4.0, 8.0), "fd": (1.0, 2.0, 4.0, 8.0, 16.0)}
# A short probe on a shared host sees less of its load swings than the run after it: the tier runs
# at half the highest speed kept (never below 1x, the real bench's own pace).
PROBE_MARGIN = 2.0
# The tier's paced runs (and so its probe) in real-time mode, as a bench runs them: the emulator and the
# DUT shim at SCHED_FIFO in the guest (root there), so the guest's one CPU goes to them before the
# bench's recorder and the peers (candump, cangen, canplayer); each leaves it when its loop ends
PROBE_EXTRA = ("--realtime",)
INS_CYCLE_S = 0.1  # the INS messages' cycle time (DBC), IMU seconds
IMU_RATE_HZ = 100.0  # the paper scenarios' IMU rate


def kept_up(result: dict | None, speed: float) -> tuple[bool, str]:
    """Whether a run across processes kept up at ``speed``, from its own result.json facts:
    every IMU sample and frame reached the bench and the DUT, the kernel dropped nothing, the
    transmitter's lateness p99 stayed within one IMU period and the DUT's (a lower bound from
    the bus, or its own figure) within one INS output cycle. The reason names the figures."""
    if result is None:
        return False, "no result.json"
    f, r = result.get("frames") or {}, result.get("run") or {}
    period_s = 1.0 / (IMU_RATE_HZ * speed)
    bad = []
    for key in ("rx_dropped_frames", "bench_imu_samples_missing", "bench_imu_frames_missing", "imu_samples_lost"):
        if f.get(key) is None or f[key] != 0:
            bad.append(f"{key} {f.get(key)}")
    if r.get("tx_late_p99_s") is None or r["tx_late_p99_s"] > period_s:
        bad.append(f"tx_late_p99_s {r.get('tx_late_p99_s')} > period {period_s:.4f} s")
    if r.get("dut_late_p99_s") is not None and r["dut_late_p99_s"] > INS_CYCLE_S / speed:
        bad.append(f"dut_late_p99_s {r['dut_late_p99_s']:.4f} > INS cycle {INS_CYCLE_S / speed:.4f} s")
    # the verdict's own bounds on the same figures (bench.oracle.facts.cannot_judge): a host the verdict
    # calls behind real time did not keep up, whatever the probe's looser test said
    host = [why for why in (result.get("reasons") or []) if why.startswith("host could not keep real time")]
    bad.extend(host)
    if r.get("emulator_error"):
        bad.append(r["emulator_error"])
    return (not bad), ("kept up" if not bad else "; ".join(bad))


def host_figures(result: dict | None) -> str:
    """The host's figures of one run, for a failure message."""
    if result is None:
        return "(no result.json)"
    f, r = result.get("frames") or {}, result.get("run") or {}
    pick = ("speed", "wall_s", "ended_by", "tx_late_p99_s", "tx_late_max_s", "dut_late_p99_s", "dut_late_max_s",
            "dut_late_ticks", "cpu_per_imu_s", "cpu_bench_s", "cpu_children_s")
    fr = ("imu_sent", "bench_imu_frames", "recorded", "rx_dropped_frames", "bench_imu_samples_missing", "imu_samples_lost")
    return (f"verdict {result.get('verdict')}, t_end_s {result.get('t_end_s')}, "
            + ", ".join(f"{k} {r.get(k)!r}" for k in pick) + ", " + ", ".join(f"{k} {f.get(k)!r}" for k in fr))


@dataclass
class HostProbe:
    layout: str
    speed: float  # the speed the tier runs at
    best_kept: float | None  # the highest probed speed the host kept (None: none of those probed)
    steps: list = field(default_factory=list)  # (speed, kept, why, wall_s)
    wall_s: float = 0.0

    def line(self) -> str:
        steps = "; ".join(f"{s:g}x {'kept' if k else 'NOT kept'} ({why}, {w:.1f} s)" for s, k, why, w in self.steps) \
            or "no step run"
        return (f"host probe {self.layout}: runs at {self.speed:g}x (highest kept "
                f"{'none probed' if self.best_kept is None else f'{self.best_kept:g}x'}, margin {PROBE_MARGIN:g}); "
                f"{steps}; probe {self.wall_s:.1f} s")


def worth_probing(speeds, margin: float = PROBE_MARGIN) -> tuple[float, ...]:
    """The probe speeds whose outcome can change the speed the tier runs at, max(1, kept / margin):
    those above ``margin``. Keeping 1x or 2x (margin 2) still means a run at 1x, and a host that
    keeps neither has the run at 1x too (its own facts then skip what needs real time), so probing
    them only cost guest start-ups (two steps, about 20 s of the tier beside the suite)."""
    return tuple(s for s in speeds if s / margin > 1.0)


def probe_host(session, scenario: str, layout: str, work_dir: Path, *, kept_at: float | None = None) -> HostProbe:
    """Short paced runs at rising speeds (:func:`worth_probing` of PROBE_SPEEDS), stopping at the
    first not kept up.

    Rising, not falling: the tier runs beside the rest of the suite on a CPU-bound host, which
    usually keeps only the lowest speeds, so from the bottom up it costs one run where from the top
    down it cost several (each seconds of start-up in a guest). ``kept_at``: a speed already known to
    be kept (the classic layout's, for FD: the same processes with one frame per sample instead of
    six), so the ladder starts above it."""
    from bench.perf import socketcan_runs as perf

    t0 = time.monotonic()
    best = kept_at
    steps = []
    for speed in (s for s in worth_probing(PROBE_SPEEDS[layout]) if kept_at is None or s > kept_at):
        t1 = time.monotonic()
        try:
            r, res, _ = perf.run_scenario_over(session, scenario, Path(work_dir) / f"x{speed:g}", speed=speed,
                                               duration_s=PROBE_DURATION_S, extra=PROBE_EXTRA)
            ok, why = kept_up(res, speed) if r.returncode in (0, 1, 3) else (False, f"exit status {r.returncode}")
        except subprocess.TimeoutExpired as err:
            ok, why = False, f"did not end within {err.timeout:.0f} s"
        steps.append((speed, ok, why, time.monotonic() - t1))
        if not ok:
            break
        best = speed
    speed = max(1.0, best / PROBE_MARGIN) if best is not None else 1.0
    return HostProbe(layout, speed, best, steps, time.monotonic() - t0)
