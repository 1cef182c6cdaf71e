"""The bench's own scenarios over SocketCAN, and case 6 of ``imu-bench perf``.

Through a session of :mod:`bench.socketcan.session` (natively, or inside the user-mode Linux
guest), ``imu-bench run -i socketcan`` and ``candump`` run as separate processes on one channel:

- :func:`run_scenario_over`: one paced run where the channel lives; :func:`run_sustained`: whether
  it lost nothing and passed;
- :func:`zero_loss_speed`: the highest ``--speed`` at which the run loses no frame and keeps its
  pace; :func:`emulator_periods`: receive periods of the emulator's paced transmitter;
- :func:`socketcan_rows`: case 6's rows: the highest zero-loss pacing speed against the
  transport's own zero-loss frame rate (:mod:`bench.perf.socketcan`), cangen periods against the
  emulator's (:func:`zero_loss_speed_rows`), or with ``quick`` one probe (:func:`socketcan_quick_rows`).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

from bench.errors import SocketCANUnavailable
from bench.perf.rows import CLOSER, LOWER, row
from bench.perf.socketcan import (PeriodStats, measure_cangen_periods, measure_rate, parse_candump_log, period_stats,
                                  zero_loss_rate)
from bench.socketcan.guest import first_line, read_json
from bench.socketcan.host import DEFAULT_CHANNELS
from bench.socketcan.session import HostSession, SocketCANSession
from bench.socketcan.status import detect


def contract_frame_rate_hz(layout: str, imu_rate_hz: float = 100.0) -> float:
    """Frames per second on the bus at 1x real time: every contract message at its DBC cycle time,
    the IMU sample messages at the IMU's rate instead (their DBC cycle time is the 100 Hz one)."""
    import dbc

    total = 0.0
    for spec in dbc.load(layout).messages:
        total += imu_rate_hz if spec.stream == "imu_sample" else 1000.0 / spec.cycle_time_ms
    return total


def run_scenario_over(session: HostSession, scenario: str, out_dir: Path, *, speed: float, duration_s: float,
                      channel: str | None = None, timeout_s: float | None = None, extra: Sequence[str] = ()
                      ) -> tuple[subprocess.CompletedProcess, dict | None, dict | None]:
    """``imu-bench run SCENARIO -i socketcan -c CH --speed S --duration D`` where the channel lives.

    Returns the process, the parsed ``result.json`` and the emulator's summary (None if absent)."""
    channel = channel or session.channels[0]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    argv = [session.python, "-m", "bench.cli.main", "run", scenario, "-i", "socketcan", "-c", channel, "--speed",
            repr(float(speed)), "--duration", repr(float(duration_s)), "--out", str(out_dir / "run"), "--json",
            str(out_dir / "result.json"), "--quiet", "--no-plot", *extra]
    r = session.run(argv, timeout_s=timeout_s if timeout_s is not None else duration_s / speed + 180.0)
    return r, read_json(out_dir / "result.json"), read_json(out_dir / "run" / "emulator-summary.json")


def run_sustained(result: Mapping | None, tx: Mapping | None = None) -> tuple[bool, str]:
    """Whether a paced run was sustained, and why not: no frame lost or dropped anywhere (bench,
    DUT shim, transmitter) and a passing verdict, i.e. the DUT shim's own timing supervision
    (deadlines scaled by the speed) accepted the stream. The transmitter's lateness is reported."""
    if result is None:
        return False, "no result.json"
    f = result.get("frames") or {}
    bad = {k: f.get(k) for k in ("imu_samples_lost", "crc_errors", "counter_errors", "bench_imu_samples_missing")
           if f.get(k)}
    dut = result.get("dut_counters") or {}
    bad.update({f"dut.{k}": dut[k] for k in ("imu_samples_lost", "e2e_frames_lost", "imu_samples_incomplete")
                if dut.get(k)})
    tx = tx or {}
    if tx.get("tx_drops"):
        bad["tx_drops"] = tx["tx_drops"]
    if result.get("verdict") != "pass":
        bad["verdict"] = f"{result.get('verdict')} ({'; '.join(result.get('reasons') or [])[:160]})"
    late = (f", transmitter lateness p99 {tx['lateness_p99_s'] * 1e3:.2f} ms at a {tx['nominal_period_s'] * 1e3:.2f} ms "
            f"period" if tx.get("lateness_p99_s") is not None and tx.get("nominal_period_s") else "")
    if bad:
        return False, ", ".join(f"{k} {v}" for k, v in bad.items()) + late
    return True, "no loss, verdict pass" + late


def zero_loss_speed(session: HostSession, scenario: str, speeds: Sequence[float], *, duration_s: float,
                    work_dir: Path, channel: str | None = None,
                    log: Callable[[float, bool, str, dict | None], None] | None = None) -> float | None:
    """The highest of the ascending ``speeds`` at which :func:`run_sustained` holds (stops at the first that fails)."""
    best = None
    for speed in speeds:
        try:
            r, res, tx = run_scenario_over(session, scenario, Path(work_dir) / f"x{speed:g}", speed=speed,
                                           duration_s=duration_s, channel=channel)
        except subprocess.TimeoutExpired as err:
            ok, why, res = False, f"the run did not end within {err.timeout:.0f} s", None
        else:
            ok, why = run_sustained(res, tx) if r.returncode in (0, 1) else \
                (False, first_line(r.stderr) or f"exit status {r.returncode}")
        if log is not None:
            log(speed, ok, why, res)
        if not ok:
            break
        best = speed
    return best


def emulator_periods(session: HostSession, scenario: str, work_dir: Path, *, duration_s: float = 5.0,
                     channel: str | None = None, message: str = "IMU_GYRO_X") -> PeriodStats:
    """Receive periods (``candump -L``) of one IMU message of the emulator's paced transmitter at 1x."""
    import dbc

    channel = channel or session.channels[0]
    layout = "fd" if message == "IMU_SAMPLE" else "classic"
    spec = dbc.load(layout).spec(message)
    dump = session.spawn(["candump", "-L", f"{channel},{spec.frame_id:03X}:7FF"])
    time.sleep(0.3 if isinstance(session, SocketCANSession) and session.kind == "uml" else 0.05)
    try:
        r, _, _ = run_scenario_over(session, scenario, Path(work_dir) / "periods", speed=1.0,
                                    duration_s=duration_s, channel=channel)
    finally:
        dump.stop(10.0)
    if r.returncode not in (0, 1):
        raise SocketCANUnavailable(f"imu-bench run {scenario} failed: {first_line(r.stderr) or r.returncode}")
    return period_stats([f[0] for f in parse_candump_log(dump.stdout)], spec.cycle_time_ms)


def scenario_at_rate(scenario: str, rate_hz: int, work_dir: Path) -> Path:
    """A shipped scenario's TOML with its ``[imu] rate_hz`` line set to ``rate_hz`` (a file for a run
    across processes, which takes a name or a path)."""
    from bench.scenario import load_scenario

    src = load_scenario(scenario).source
    if src is None or not Path(src).is_file():
        raise ValueError(f"scenario {scenario!r} has no source file to rewrite")
    src = Path(src)
    lines = src.read_text().splitlines()
    hits = [i for i, ln in enumerate(lines) if ln.split("#")[0].strip().startswith("rate_hz")]
    if len(hits) != 1:
        raise ValueError(f"{src}: expected one rate_hz line, found {len(hits)}")
    lines[hits[0]] = f"rate_hz = {int(rate_hz)}"
    out = Path(work_dir) / f"{scenario}-{int(rate_hz)}hz.toml"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out


def python_can_calls_per_sample(layout: str, imu_rate_hz: float = 100.0) -> float:
    """The baseline of the system call breakdown: python-can's ``SocketcanBus`` makes three system
    calls per frame on each side (``recv``: ``time()``, ``select``, ``recvmsg``; ``send``: ``time()``,
    ``select``, ``send``), and a frame of the run is sent once and received twice (DUT, bench): 9 per
    frame, over the frames per IMU sample at 1x (the DUT's INS outputs included: sent once, read once)."""
    import dbc

    imu = status = ins = 0.0
    for spec in dbc.load(layout).messages:
        per_sample = 1.0 if spec.stream == "imu_sample" else (1000.0 / spec.cycle_time_ms) / imu_rate_hz
        if spec.stream == "imu_sample":
            imu += per_sample
        elif spec.stream.startswith("imu_"):
            status += per_sample
        elif spec.stream.startswith("ins_"):
            ins += per_sample
    return 9.0 * (imu + status) + 6.0 * ins


def syscall_rows(s: HostSession, where: str, work: Path, quick: bool) -> list[dict]:
    """Where the time goes inside the guest: system calls per IMU sample of each process of a paced
    run (strace), against python-can's own per-frame calls, and what one system call costs there."""
    from bench.perf.socketcan import syscall_breakdown, syscall_costs_us

    rows = []
    cost = syscall_costs_us(s)
    host_clock_us = _host_clock_us()
    rows.append(row("6 SocketCAN", f"one system call (clock_gettime) inside {where}", cost["clock_gettime_us"], "us",
                    "the same call on this host", host_clock_us, better=LOWER,
                    note="lower is better; inside the guest: select on a CAN socket "
                    f"{cost.get('select_us', float('nan')):.1f} us, an empty recvmsg "
                    f"{cost.get('recvmsg_empty_us', float('nan')):.1f} us (user-mode Linux traps each call)"))
    try:
        b = syscall_breakdown(s, "paper-fig6-8", work, speed=1.0, window_s=3.0 if quick else 6.0)
    except SocketCANUnavailable as err:
        rows.append(row("6 SocketCAN", "system calls per IMU sample (emulator + DUT + bench)", None, "calls", "", None,
                        better=LOWER, note=str(err)))
        return rows
    tot = b["total_per_sample"]
    detail = "; ".join(f"{k} {tot.get(k, 0):.1f} ({', '.join(f'{n} {c:.1f}' for n, c in list(v.items())[:4])})"
                       for k, v in b["per_sample"].items())
    total = sum(tot.values())
    rows.append(row("6 SocketCAN", f"system calls per IMU sample, paper-fig6-8 (classic, 100 Hz) at 1x over {where}",
                    total, "calls", "python-can SocketcanBus: 3 per frame sent or received (9 per IMU frame)",
                    round(python_can_calls_per_sample("classic"), 1), better=LOWER,
                    note=f"lower is better; strace -c on each process for {b['samples']} samples (counted from the "
                         f"recording's growth; the tracers attach one after the other, so about +-20 %): {detail}; "
                         f"x {cost['clock_gettime_us']:.0f} us each inside the guest"))
    return rows


def _host_clock_us(count: int = 20000) -> float:
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(count):
            time.monotonic()
        best = min(best, (time.perf_counter_ns() - t0) / count / 1e3)
    return best


def socketcan_rows(quick: bool) -> list[dict]:
    """Case 6: one row saying why when this machine has no provider; the speed search, or with
    ``quick`` one probe."""
    case, name = "6 SocketCAN", "highest zero-loss pacing speed, paper scenario"
    st = detect()
    if st.kind == "none":
        return [row(case, name, None, "x real time", "", None, note=f"no SocketCAN provider here: {st.reason}")]
    if not quick:
        return zero_loss_speed_rows(False)
    return socketcan_quick_rows()


def zero_loss_speed_rows(quick: bool) -> list[dict]:
    """``imu-bench perf`` rows: the paper's scenario over SocketCAN at the highest zero-loss pacing speed
    (both layouts) against the transport's own zero-loss frame rate, and cangen periods against the
    emulator's paced transmitter on the same channel, all measured in one provider session."""
    # quick: a smoke test of the whole path in well under a minute (two speeds, short runs)
    duration_s = 8.0 if quick else 30.0
    speeds = (2.0, 8.0) if quick else (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0)
    rates = (1000, 3000) if quick else (1000, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 6000, 8000)
    rows = []
    work = Path(tempfile.mkdtemp(prefix="imu-bench-perf-socketcan-"))
    try:
        with SocketCANSession(DEFAULT_CHANNELS) as s:
            where = f"{s.kind}" + (f", user-mode Linux {s.guest.info.get('kernel')}, 1 CPU" if s.kind == "uml" else "")
            transport = zero_loss_rate(s, rates, duration_s=1.0 if quick else 10.0, receivers=2)
            for layout, scenario in (("classic", "paper-fig6-8"), ("fd", "paper-fd")):
                per_1x = contract_frame_rate_hz(layout)
                target = ">= 8x (issue 19)" if layout == "classic" else ""
                stopped: list[str] = []
                best = zero_loss_speed(s, scenario, speeds, duration_s=duration_s, work_dir=work / layout,
                                       log=lambda sp, ok, why, _res: None if ok else stopped.append(f"{sp:g}x: {why}"))
                ceiling = transport / per_1x if transport else None
                rows.append(row("6 SocketCAN", f"highest zero-loss pacing speed, {scenario} ({layout}, 100 Hz, "
                                f"{per_1x:.0f} frames/s at 1x) over {where}", best, "x real time",
                                "python-can sender + 2 receivers, zero-loss frame rate / frames per 1x",
                                None if ceiling is None else round(ceiling, 2), target=target,
                                met=None if quick or not target else (best or 0.0) >= 8.0,
                                note="higher is better; speeds probed "
                                + ", ".join(f"{v:g}" for v in speeds) + f", {duration_s:g} s of IMU time each"
                                + (f"; stopped at {stopped[0]}" if stopped else "")))
            fast = scenario_at_rate("paper-fig6-8", 400, work / "400hz")
            ok400, why400 = _one_run(s, str(fast), work / "x1-400hz", speed=1.0, duration_s=duration_s)
            per_400 = contract_frame_rate_hz("classic", 400.0)
            rows.append(row("6 SocketCAN", f"zero loss at 1x, paper-fig6-8 at 400 Hz (classic, {per_400:.0f} frames/s) "
                            f"over {where}", 1.0 if ok400 else 0.0, "1 = zero loss and pass",
                            "python-can sender + 2 receivers: the transport's zero-loss frame rate / frames per s",
                            None if transport is None else round(transport / per_400, 2),
                            target="zero loss at 1x (issue 19)", met=None if quick else ok400,
                            note=f"{duration_s:g} s of IMU time: {why400}"))
            rows.extend(syscall_rows(s, where, work, quick))
            cg = measure_cangen_periods(s, gap_ms=10.0, count=100 if quick else 500)
            em = emulator_periods(s, "paper-fig6-8", work, duration_s=2.0 if quick else 6.0)
            rows.append(row("6 SocketCAN", f"cangen -g 10 period p99 on {s.channels[0]} ({where})", cg.p99_ms, "ms",
                            "emulator paced transmitter, IMU_GYRO_X at 100 Hz, p99", em.p99_ms, better=LOWER,
                            note=f"cangen mean {cg.mean_ms:.3f} std {cg.std_ms:.3f} max {cg.max_ms:.3f}; emulator "
                            f"mean {em.mean_ms:.3f} std {em.std_ms:.3f} max {em.max_ms:.3f} ms; lower is better"))
            rows.append(row("6 SocketCAN", f"cangen -g 10 mean period on {s.channels[0]}", cg.mean_ms, "ms",
                            "emulator paced transmitter mean period", em.mean_ms, better=CLOSER, target="10 ms",
                            note="closer to 10 is better: cangen sleeps after each send and drifts"))
            if s.kind == "uml":
                rows.append(row("6 SocketCAN", "user-mode Linux boot to channels up", s.boot_time_s, "s", "", None,
                                better=LOWER, note="lower is better"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rows


def _one_run(s: HostSession, scenario: str, work: Path, *, speed: float, duration_s: float) -> tuple[bool, str]:
    try:
        r, res, tx = run_scenario_over(s, scenario, work, speed=speed, duration_s=duration_s)
    except subprocess.TimeoutExpired as err:
        return False, f"the run did not end within {err.timeout:.0f} s"
    if r.returncode not in (0, 1):
        return False, first_line(r.stderr) or f"exit status {r.returncode}"
    return run_sustained(res, tx)


def socketcan_quick_rows(speed: float = 4.0, duration_s: float = 4.0) -> list[dict]:
    """One probe instead of the speed search: the paper's scenario at ``speed`` for ``duration_s``
    of IMU time, and the transport at the frame rate that speed needs (a smoke test)."""
    work = Path(tempfile.mkdtemp(prefix="imu-bench-perf-socketcan-"))
    try:
        with SocketCANSession(DEFAULT_CHANNELS) as s:
            where = s.kind + (f", user-mode Linux {s.guest.info.get('kernel')}, 1 CPU" if s.kind == "uml" else "")
            per_1x = contract_frame_rate_hz("classic")
            best = zero_loss_speed(s, "paper-fig6-8", (speed,), duration_s=duration_s, work_dir=work)
            probe = measure_rate(s, rate_hz=speed * per_1x, duration_s=1.0, receivers=2)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return [row("6 SocketCAN", f"zero-loss pacing at {speed:g} x, paper scenario (classic, {per_1x:.0f} frames/s "
                f"at 1x) over {where} (quick: one speed probed)", best if best is not None else 0.0, "x real time",
                f"python-can sender + 2 receivers at {speed * per_1x:.0f} frames/s: zero loss -> {speed:g}, else 0",
                speed if probe.sustained else 0.0,
                note=f"{duration_s:g} s of IMU time; transport probe: {probe.line()}")]
