"""`imu-bench perf`: every speed the issues name, each against a baseline measured in the same run.

The machines are shared and noisy: absolute figures drift, ratios hold. Each row is
``{"case", "name", "value", "unit", "baseline", "baseline_value", "ratio", "target", "note"}``;
``ratio`` is ours over the baseline's figure of merit (higher is better for rates, lower for
times, said in ``note``).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

import dbc


def _row(case, name, value, unit, baseline, baseline_value, ratio, target="", note=""):
    return {"case": case, "name": name, "value": value, "unit": unit, "baseline": baseline,
            "baseline_value": baseline_value, "ratio": ratio, "target": target, "note": note}


def _imu_signals(k: int) -> dict:
    return {"SampleCounter": k % 65536, "GyroCountX": (k * 123457) % 2**32, "GyroCountY": (k * 7) % 2**32,
            "GyroCountZ": (k * 99991) % 2**32, "AccelCountX": (k * 31) % 2**32, "AccelCountY": (k * 5) % 2**32,
            "AccelCountZ": (k * 980665) % 2**32}


# ---------------------------------------------------------------- 2. the codec
def codec_rows(n_samples: int) -> list[dict]:
    rows = []
    for layout in dbc.LAYOUTS:
        c = dbc.load(layout)
        names = c.streams["imu_sample"]
        cms = [c.db.get_message_by_name(n) for n in names]
        sigs = [_imu_signals(k) for k in range(n_samples)]
        enc = c.encoder()
        t0 = time.perf_counter()
        frames = []
        for s in sigs:
            frames.extend(enc.encode_stream("imu_sample", s))
        t_ours = time.perf_counter() - t0
        full = []
        for s in sigs:
            for cm in cms:
                full.append({**{k: s[k] for k in (x.name for x in cm.signals) if k in s}, "E2E_Counter": 0, "E2E_CRC": 0})
        t0 = time.perf_counter()
        for i, d in enumerate(full):
            cms[i % len(cms)].encode(d, strict=True)
        t_ct = time.perf_counter() - t0
        nf = len(frames)
        rows.append(_row("2 codec", f"encode with E2E ({layout})", nf / t_ours, "frames/s",
                         "cantools Message.encode (no E2E)", nf / t_ct, t_ct / t_ours, "", "higher is better"))
        chk = c.checker()
        t0 = time.perf_counter()
        for f in frames:
            chk.check(f)
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        for i, f in enumerate(frames):
            cms[i % len(cms)].decode(f.data)
        t_ct = time.perf_counter() - t0
        rows.append(_row("2 codec", f"decode and check ({layout})", nf / t_ours, "frames/s",
                         "cantools Message.decode (no check)", nf / t_ct, t_ct / t_ours, "", "higher is better"))
    return rows


# ---------------------------------------------------------------- 1. end to end
def raw_baseline_samples_per_s(layout: str, n_samples: int) -> float:
    """The same frames encoded with cantools and passed through python-can's virtual bus, nothing else."""
    c = dbc.load(layout)
    cms = [c.db.get_message_by_name(n) for n in c.streams["imu_sample"]]
    ch = f"perf-raw-{os.getpid()}-{layout}"
    tx = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        t0 = time.perf_counter()
        for k in range(n_samples):
            s = _imu_signals(k)
            for cm in cms:
                d = {x.name: s.get(x.name, 0) for x in cm.signals}
                tx.send(can.Message(arbitration_id=cm.frame_id, data=cm.encode(d), is_extended_id=False, is_fd=cm.is_fd))
                rx.recv(0)
        return n_samples / (time.perf_counter() - t0)
    finally:
        tx.shutdown()
        rx.shutdown()


def end_to_end_rows(quick: bool) -> list[dict]:
    from bench import runner
    from bench.scenario import load_scenario, override

    rows = []
    combos = [(100, "classic")] if quick else [(100, "classic"), (100, "fd"), (400, "classic"), (400, "fd")]
    fine_s = 20.0 if quick else 300.0
    for rate, layout in combos:
        s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate, "imu.layout": layout, "alignment.fine_s": fine_s})
        with tempfile.TemporaryDirectory() as d:
            res = runner.run(s, runner.RunOptions(out_dir=Path(d), plot=False))
        rtf = res["run"]["realtime_factor"]
        n = int(fine_s * rate)
        base = raw_baseline_samples_per_s(layout, min(n, 30000 if not quick else 2000)) / rate
        rows.append(_row("1 end to end", f"paper scenario {fine_s:.0f} s, {rate} Hz, {layout}, recording", rtf,
                         "x real time", "cantools encode + virtual bus only", base, rtf / base,
                         ">= 100 x, ratio >= 0.5" if (rate, layout) == (100, "classic") else "", "higher is better"))
    return rows


# ---------------------------------------------------------------- 3. the DUT shim
def shim_rows(quick: bool) -> list[dict]:
    from dut_shim import benchmark

    return [dict(_row("3 DUT shim", r["name"], r["value"], r["unit"], r.get("baseline", ""), r.get("baseline_value"),
                      r.get("ratio"), r.get("target", ""), r.get("note", ""))) for r in benchmark.run_benchmark(quick)]


def emulator_rows(quick: bool) -> list[dict]:
    from emulator import benchmark

    return [dict(_row("0 emulator", r["name"], r["value"], r["unit"], r.get("baseline", ""), r.get("baseline_value"),
                      r.get("ratio"), r.get("target", ""), r.get("note", ""))) for r in benchmark.run_benchmark(quick)]


# ---------------------------------------------------------------- 4. pacing
def _period_stats(stamps: list[float], period: float) -> tuple[float, float, float]:
    d = np.abs(np.diff(np.asarray(stamps)) - period)
    return float(np.percentile(d, 50)), float(np.percentile(d, 99)), float(d.max())


def pacing_rows(quick: bool) -> list[dict]:
    """Period error of our paced transmitter vs python-can send_periodic with a modifier callback."""
    from bench import wiring
    from bench.scenario import load_scenario, override
    import emulator

    rows = []
    duration = 2.0 if quick else 10.0
    for rate in (100, 400):
        period = 1.0 / rate
        s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate, "imu.layout": "fd"})
        cfg = wiring.imu_config(s)
        c = dbc.load("fd")
        ch = f"perf-pace-{os.getpid()}-{rate}"
        tx_bus = can.Bus(interface="virtual", channel=ch)
        rx = can.Bus(interface="virtual", channel=ch, rx_queue_size=0)
        stamps: list[float] = []
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                m = rx.recv(0.05)
                if m is not None and m.arbitration_id == 0x100:
                    stamps.append(m.timestamp)
        th = threading.Thread(target=listen, daemon=True)
        th.start()
        tx = emulator.Transmitter(tx_bus, c, cfg)
        gen = emulator.ImuGenerator(cfg, np.random.default_rng(1))
        tx.run_paced(gen, duration, speed=1.0)
        time.sleep(0.1)
        ours = list(stamps)
        stamps.clear()
        # python-can's thread-based periodic task with a modifier callback (live counters)
        enc = c.encoder()
        k = [0]

        def modifier(msg):
            k[0] += 1
            msg.data = bytearray(enc.encode_bytes("IMU_SAMPLE", _imu_signals(k[0])))
        first = enc.encode("IMU_SAMPLE", _imu_signals(0))
        task = tx_bus.send_periodic(first, period, modifier_callback=modifier)
        time.sleep(duration)
        task.stop()
        time.sleep(0.1)
        theirs = list(stamps)
        stop.set()
        th.join()
        tx_bus.shutdown()
        rx.shutdown()
        o = _period_stats(ours, period)
        t = _period_stats(theirs, period)
        for name, i in (("p50", 0), ("p99", 1), ("max", 2)):
            rows.append(_row("4 pacing", f"{rate} Hz period error {name}, {duration:.0f} s", o[i] * 1e6, "us",
                             "python-can send_periodic + modifier_callback", t[i] * 1e6,
                             (t[i] / o[i]) if o[i] > 0 else float("inf"),
                             "p99 <= python-can's" if name == "p99" else "", "lower is better; ratio = theirs/ours"))
    return rows


# ---------------------------------------------------------------- 5. memory
def memory_rows(quick: bool) -> list[dict]:
    """Peak RSS of a long 400 Hz run with recording, sampled at 10 min and at the end, in a child process."""
    minutes = (2, 6) if quick else (10, 60)
    code = (
        "import resource, sys, tempfile, json\n"
        "from pathlib import Path\n"
        "from bench import runner\n"
        "from bench.scenario import load_scenario, override\n"
        "out = {}\n"
        "for m in %r:\n"
        "    s = override(load_scenario('paper-fig6-8'), {'imu.rate_hz': 400, 'alignment.fine_s': m * 60.0})\n"
        "    with tempfile.TemporaryDirectory() as d:\n"
        "        runner.run(s, runner.RunOptions(out_dir=Path(d), plot=False))\n"
        "    out[m] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
        "print(json.dumps(out))\n"
    ) % (minutes,)
    rows = []
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=3600)
    if p.returncode != 0:
        raise RuntimeError(f"memory run failed: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else p.returncode}")
    rss = json.loads(p.stdout.strip().splitlines()[-1])
    base = subprocess.run([sys.executable, "-c", "import resource, numpy, can, cantools, bench.runner, emulator, dut_shim;"
                           "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/1024)"], capture_output=True, text=True)
    base_mb = float(base.stdout.strip())
    a, b = (str(m) for m in minutes)
    rows.append(_row("5 memory", f"peak RSS after {a} min at 400 Hz, recording", rss[a], "MB", "interpreter + imports only", base_mb,
                     rss[a] / base_mb, "< 300 MB", "lower is better"))
    rows.append(_row("5 memory", f"peak RSS after {b} min at 400 Hz, recording", rss[b], "MB", f"the same after {a} min", rss[a],
                     rss[b] / rss[a], "< 300 MB and flat (ratio ~1)", "flat: ratio near 1"))
    return rows


# ---------------------------------------------------------------- 6. SocketCAN
def socketcan_rows(quick: bool) -> list[dict]:
    try:
        from bench import socketcan
    except ImportError:
        return [_row("6 SocketCAN", "highest zero-loss pacing speed", None, "x real time", "", None, None, "", "provider not installed")]
    st = socketcan.detect()
    if st.kind == "none":
        return [_row("6 SocketCAN", "highest zero-loss pacing speed", None, "x real time", "", None, None, "", f"no SocketCAN: {st.reason}")]
    finder = getattr(socketcan, "zero_loss_speed_rows", None)
    if finder is None:
        return [_row("6 SocketCAN", "highest zero-loss pacing speed", None, "x real time", "", None, None, "", "not measured by this provider")]
    return finder(quick)


CASES = {
    "codec": lambda q: codec_rows(2000 if q else 20000),
    "emulator": emulator_rows,
    "end_to_end": end_to_end_rows,
    "shim": shim_rows,
    "pacing": pacing_rows,
    "memory": memory_rows,
    "socketcan": socketcan_rows,
}


def run_all(quick: bool, only=None, log=None) -> list[dict]:
    rows = []
    for name, fn in CASES.items():
        if only and name not in only:
            continue
        if log:
            log(f"measuring {name} ...")
        try:
            rows.extend(fn(quick))
        except Exception as err:  # a failed case is reported as a row, the others still run
            rows.append(_row(name, "failed", None, "", "", None, None, "", f"{type(err).__name__}: {err}"))
    return rows


def format_table(rows: list[dict]) -> str:
    def f(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
        return str(v)
    head = ("case", "measurement", "value", "unit", "baseline", "baseline value", "ratio", "target")
    body = [(r["case"], r["name"], f(r["value"]), r["unit"], r["baseline"], f(r["baseline_value"]), f(r["ratio"]), r["target"])
            for r in rows]
    widths = [max(len(str(x[i])) for x in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(str(x[i]).ljust(widths[i]) for i in range(len(head))) for x in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    notes = [f"  {r['case']} / {r['name']}: {r['note']}" for r in rows if r["note"] and r["value"] is None]
    return "\n".join(lines + notes)
