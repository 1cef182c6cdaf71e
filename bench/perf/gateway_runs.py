"""Runs across processes through the fault gateway over SocketCAN: the ``gateway_runs`` case of
``imu-bench perf`` (issue 17: zero loss at 1x for the paper's scenario in both layouts, and the
highest zero-loss speed through the gateway).

The chain: ``imu-emulator`` on vcan0 -> ``imu-bench gateway`` -> ``dut-shim`` on vcan1, the bench
listening on vcan1 and recording vcan0 too (``imu-bench run -i socketcan -c vcan0 --dut-channel
vcan1``), natively or inside the user-mode Linux guest (one CPU for the four processes). The
baseline of every row is the same scenario in the same session on one channel (emulator and DUT
shim on vcan0, no gateway), so the ratio is what the gateway costs.

A run is sustained (:func:`gateway_sustained`) when :func:`bench.perf.socketcan_runs.run_sustained`
holds (nothing lost anywhere, the verdict passes) and, through the gateway, every frame the
emulator sent was read on vcan0 by the bench and received and forwarded by the gateway, without a
bus error.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

from bench.perf.rows import row
from bench.perf.socketcan_runs import run_scenario_over, run_sustained
from bench.socketcan.guest import first_line

__all__ = ["gateway_rows", "gateway_sustained", "gateway_zero_loss_speed", "run_through_gateway"]

CASE = "10 gateway"
SCENARIOS = (("classic", "paper-fig6-8"), ("fd", "paper-fd"))


def run_through_gateway(session, scenario: str, out_dir: Path, *, speed: float, duration_s: float,
                        gateway: bool = True, extra: Sequence[str] = ()):
    """One paced run where the channels live: through the gateway (vcan0 -> vcan1), or with
    ``gateway=False`` on vcan0 alone (the baseline). Returns (process, result.json, emulator summary)."""
    more = ["--dut-channel", session.channels[1]] if gateway else []
    return run_scenario_over(session, scenario, out_dir, speed=speed, duration_s=duration_s,
                             channel=session.channels[0], extra=[*more, *extra])


def gateway_sustained(result: Mapping | None, tx: Mapping | None = None) -> tuple[bool, str]:
    """Whether a run (through the gateway or not) was sustained, and why not."""
    ok, why = run_sustained(result, tx)
    if result is None or (result.get("run") or {}).get("layout") != "gateway":
        return ok, why
    r = result["run"]
    gw = (r.get("gateway") or {}).get("summary") or {}
    a = gw.get("imu_to_ins") or {}
    bad = []
    sent = r.get("imu_sent")
    if r.get("imu_side_frames") != sent:
        bad.append(f"read on the IMU's channel {r.get('imu_side_frames')} of {sent}")
    if a.get("received") != sent or a.get("sent") != sent:
        bad.append(f"gateway received {a.get('received')} and sent {a.get('sent')} of {sent}")
    if gw.get("bus_errors"):
        bad.append(f"gateway bus errors {gw['bus_errors']}")
    drops = (gw.get("kernel_rx_drops") or {}).get("imu_side")
    if drops:
        bad.append(f"the kernel dropped {drops} frames before the gateway read them")
    if not bad:
        return ok, why
    return False, ", ".join(bad) + ("" if ok else f", {why}")


def _facts(result: Mapping | None) -> str:
    """The run's own figures: frames lost, kernel drops, the transmitter's lateness, the load."""
    if not result:
        return ""
    f, r = result.get("frames") or {}, result.get("run") or {}
    late = r.get("tx_late_p99_s")
    return (f"; samples lost {f.get('imu_samples_lost')}, missing at the bench {f.get('bench_imu_samples_missing')}, "
            f"kernel drops {f.get('rx_dropped_frames')}, transmitter lateness p99 "
            f"{'-' if late is None else f'{late * 1e3:.1f} ms'}, CPU {r.get('cpu_per_imu_s')} s per IMU s")


def _latency(result: Mapping | None) -> str:
    a = ((((result or {}).get("run") or {}).get("gateway") or {}).get("summary") or {}).get("imu_to_ins") or {}
    lat = a.get("latency_in_gateway") or {}
    if not lat.get("frames"):
        return ""
    return f"; in the gateway IMU->INS p50 {lat.get('p50_us')} us, p99 {lat.get('p99_us')} us, max {lat.get('max_us')} us"


def _attempt(session, scenario, out_dir, *, speed, duration_s, gateway) -> tuple[bool, str, dict | None]:
    try:
        r, res, tx = run_through_gateway(session, scenario, out_dir, speed=speed, duration_s=duration_s,
                                         gateway=gateway)
    except subprocess.TimeoutExpired as err:
        return False, f"the run did not end within {err.timeout:.0f} s", None
    if r.returncode not in (0, 1, 3):  # 3: inconclusive (the host did not keep up), judged below with why
        return False, first_line(r.stderr) or f"exit status {r.returncode}", res
    ok, why = gateway_sustained(res, tx)
    return ok, why, res


def gateway_zero_loss_speed(session, scenario: str, speeds: Sequence[float], *, duration_s: float, work_dir: Path,
                            gateway: bool = True) -> tuple[float | None, list[str]]:
    """The highest of the ascending ``speeds`` sustained (stops at the first that is not), and a
    line per speed tried."""
    best, lines = None, []
    for speed in speeds:
        ok, why, res = _attempt(session, scenario, Path(work_dir) / f"x{speed:g}", speed=speed,
                                duration_s=duration_s, gateway=gateway)
        lines.append(f"{speed:g}x {'sustained' if ok else 'not'} ({why}{_facts(res)}{_latency(res)})")
        if not ok:
            break
        best = speed
    return best, lines


def _load() -> str:
    import os

    try:
        return f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    except OSError:
        return "unknown"


def gateway_rows(quick: bool) -> list[dict]:
    """Zero loss at 1x per layout (through the gateway against one channel), and the highest
    zero-loss speed through the gateway (classic) against one channel's."""
    from bench.socketcan.host import DEFAULT_CHANNELS
    from bench.socketcan.session import SocketCANSession
    from bench.socketcan.status import detect

    st = detect()
    if st.kind == "none":
        return [row(CASE, "zero loss at 1x through the gateway", None, "", "", None,
                    note=f"no SocketCAN provider here: {st.reason}")]
    # quick: both layouts still (the figure issue 17 asks for), shorter runs, two speeds
    duration_s = 8.0 if quick else 30.0
    speeds = (1.0, 2.0) if quick else (1.0, 2.0, 3.0, 4.0, 6.0, 8.0)
    rows = []
    work = Path(tempfile.mkdtemp(prefix="imu-bench-perf-gateway-"))
    try:
        with SocketCANSession(DEFAULT_CHANNELS) as s:
            where = s.kind + (f", user-mode Linux {s.guest.info.get('kernel')}, 1 CPU" if s.kind == "uml" else "")
            for layout, scenario in SCENARIOS:
                ok_gw, why_gw, res = _attempt(s, scenario, work / layout / "gw1", speed=1.0, duration_s=duration_s,
                                              gateway=True)
                ok_one, why_one, res_one = _attempt(s, scenario, work / layout / "one1", speed=1.0, duration_s=duration_s,
                                              gateway=False)
                rows.append(row(CASE, f"zero loss at 1x, {scenario} ({layout}): emulator -> gateway -> DUT shim over "
                                f"{where}", 1.0 if ok_gw else 0.0, "1 = sustained", "the same on one channel, no gateway",
                                1.0 if ok_one else 0.0, target="zero loss at 1x (issue 17)", met=ok_gw,
                                note=f"{duration_s:g} s of IMU time; load {_load()}; through the gateway: {why_gw}"
                                     f"{_facts(res)}{_latency(res)}; one channel: {why_one}{_facts(res_one)}"))
            best_gw, lines_gw = gateway_zero_loss_speed(s, "paper-fig6-8", speeds, duration_s=duration_s,
                                                        work_dir=work / "ladder-gw")
            best_one, lines_one = gateway_zero_loss_speed(s, "paper-fig6-8", speeds, duration_s=duration_s,
                                                          work_dir=work / "ladder-one", gateway=False)
            rows.append(row(CASE, f"highest zero-loss speed through the gateway, paper-fig6-8 (classic) over {where}",
                            best_gw if best_gw is not None else 0.0, "x real time",
                            "the highest zero-loss speed on one channel, no gateway",
                            best_one if best_one is not None else 0.0,
                            note="higher is better; speeds " + ", ".join(f"{v:g}" for v in speeds)
                                 + f", {duration_s:g} s of IMU time each; through the gateway: " + "; ".join(lines_gw)
                                 + "; one channel: " + "; ".join(lines_one)))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rows
