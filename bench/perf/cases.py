"""`imu-bench perf`: every speed the issues name, each against a baseline measured in the same run.

The machines are shared and noisy: absolute figures drift, ratios hold. Every row has the form
of :mod:`bench.perf.rows` (``ratio = value / baseline_value``, ``better``, ``target``, ``met``).

The cases (issue 9), each in the module named:

1. end to end, in one process: the paper's scenario at 100 and 400 Hz, both layouts, recording on,
   against the run's own frames through cantools and python-can's virtual bus (``throughput``);
2. the codec: encode-with-E2E and decode-and-check against plain cantools (``throughput``);
3. the DUT shim: microseconds per IMU sample against the codec's check (``throughput``);
4. pacing on the real clock, 100 and 400 Hz: the emulator's paced transmitter against python-can's
   ``send_periodic`` (``pacing``);
5. memory: peak RSS of a 1-hour 400 Hz run with recording, at 10 and at 60 min (``memory``);
6. over SocketCAN (native or user-mode Linux): the highest zero-loss pacing speed (``socketcan_runs``);
7. the DUT's alignment modes: cost per sample at 400 Hz against fixed-gain, the Kalman update
   against the tick budget (``modes``);
8. campaigns: runs per hour on 1 and 2 workers, the coordinator's memory, Dask's overhead per run
   against the local pool (``campaign``).

The emulator's own benchmark (issues 3 and 19: sample generation, lock-step transmitter) is appended
(``emulator``).
``quick`` runs a reduced set in under a minute (a smoke test: shorter runs, fewer repeats, one
SocketCAN probe instead of the speed search). What is printed is :mod:`bench.perf.table`.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

from bench.perf.memory import memory_rows
from bench.perf.pacing import pacing_rows
from bench.perf.rows import normalise, row
from bench.perf.socketcan_runs import socketcan_rows
from bench.perf.emulator import emulator_rows
from bench.perf.throughput import codec_rows, end_to_end_rows, shim_rows


CASES: dict[str, Callable[[bool], list[dict]]] = {
    "end_to_end": end_to_end_rows,
    "codec": codec_rows,
    "shim": shim_rows,
    "pacing": pacing_rows,
    "memory": memory_rows,
    "socketcan": socketcan_rows,
    "emulator": emulator_rows,
    "modes": lambda quick: __import__("bench.perf.modes", fromlist=["modes_rows"]).modes_rows(quick),
    "gateway_runs": lambda quick: __import__("bench.perf.gateway_runs", fromlist=["gateway_rows"]).gateway_rows(quick),
    "campaign": lambda quick: __import__("bench.perf.campaign", fromlist=["campaign_rows"]).campaign_rows(quick),
    "startup": lambda quick: __import__("bench.perf.startup", fromlist=["startup_rows"]).startup_rows(quick),
    "gateway": lambda quick: __import__("bench.perf.gateway", fromlist=["gateway_rows"]).gateway_rows(quick),
}


def run_all(quick: bool, only: Iterable[str] | None = None, log: Callable[[str], None] | None = None,
            on_case: Callable[[list[dict]], None] | None = None) -> list[dict]:
    """Every case's rows, in order; a case that fails becomes one row saying why (the others still
    run). ``on_case(rows so far)`` after each case (to save partial results of a long run)."""
    rows: list[dict] = []
    for name, fn in CASES.items():
        if only and name not in only:
            continue
        if log:
            log(f"imu-bench perf: measuring {name} ...")
        t0 = time.perf_counter()
        try:
            rows.extend(normalise(r) for r in fn(quick))
        except Exception as err:  # noqa: BLE001 - reported in the table, never hidden
            rows.append(row(name, "failed", None, "", "", None, note=f"{type(err).__name__}: {err}"))
        if log:
            log(f"imu-bench perf: {name} took {time.perf_counter() - t0:.1f} s")
        if on_case is not None:
            on_case(rows)
    return rows
