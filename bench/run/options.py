"""What a run is asked to do (:class:`RunOptions`), and what both modes of a run share: its
length in samples, its manifest's content, the progress bar, the signal caught while deferred.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Optional

from bench.errors import BenchError
from bench.run import wiring
from bench.run.buses import BusSpec

if TYPE_CHECKING:
    import can

    import dbc
    import dut_shim

    from bench.run.lockstep import Dut

__all__ = ["RunInterrupted", "RunOptions", "ShimFactory", "end_samples", "manifest_content", "Progress",
           "signal_caught"]

ShimFactory = Callable[["dut_shim.ShimConfig", "dbc.Contract", "can.BusABC"], "Dut"]
"""Builds the in-process DUT from its configuration, the contract and the bus it sends on."""


@dataclass
class RunOptions:
    out_dir: Path
    bus: BusSpec | None = None  # None: in process, lock-step (over ``transport``)
    speed: float = 1.0
    dut: str = "shim"  # "shim" or "external"
    # across processes: the DUT's own channel (same interface); the bench's fault gateway forwards
    # between bus.channel (the IMU's) and it, injecting the scenario's [[faults]] (bench.run.processes)
    dut_channel: str | None = None
    # across processes: the emulator in real-time mode (SCHED_FIFO where permitted, pinned to ``cpu``)
    realtime: bool = False
    cpu: int | None = None
    log_name: str = "frames.log"
    progress: bool = False
    plot: bool = True
    duration_s: float | None = None  # default: the scenario's end
    startup_timeout_s: float = 30.0
    extra_manifest: dict[str, Any] = field(default_factory=dict)
    force: bool = False  # replace a previous run in out_dir (moved aside, deleted once this run is committed)
    # in-process only: build the DUT from (ShimConfig, contract, tx_bus) instead of dut_shim.Shim,
    # e.g. a deliberately wrong DUT in the tests that prove the verdict can fail
    shim_factory: Optional[ShimFactory] = None
    # in-process only: "memory" (bench.run.memory, the default: the virtual bus's frames without the
    # bus) or "virtual" (python-can's virtual bus, as `imu-bench run -i virtual`); the same artifacts
    transport: str = "memory"
    # no recording and no plot (campaigns): result.json's run.recording is false, artifacts.log null;
    # the monitor still checks every frame and the verdict is the same
    results_only: bool = False


class RunInterrupted(BenchError):
    """The run was stopped by SIGINT or SIGTERM; what was recorded is kept."""

    def __init__(self, signal_name: str, out_dir: Path):
        super().__init__(f"run interrupted by {signal_name}; recording kept in {out_dir}")
        self.signal_name = signal_name
        self.exit_status = 130 if signal_name == "SIGINT" else 143


def end_samples(scenario, opts: RunOptions) -> int:
    """The run's length in IMU samples: ``opts.duration_s`` or the scenario's end, at its rate."""
    t_end = opts.duration_s if opts.duration_s is not None else wiring.run_end_s(scenario)
    return int(round(t_end * scenario.imu.rate_hz))


def signal_caught() -> str | None:
    """A SIGINT / SIGTERM the command's guard caught while it was deferred (None without the guard)."""
    from bench.sigguard import GUARD

    return GUARD.caught if GUARD.installed else None


class Progress:
    """A progress bar on stderr in samples (only when enabled, and only for runs of a few seconds)."""

    def __init__(self, enabled: bool, total: int, desc: str):
        self.bar = None
        self._k = 0
        if enabled:
            from tqdm import tqdm

            # delay: runs shorter than a couple of seconds never show a bar
            self.bar = tqdm(total=total, desc=desc, unit="sample", unit_scale=True, delay=2.0, leave=False,
                            file=sys.stderr, dynamic_ncols=True)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def on_block_end(self, step) -> None:
        """A lock-step observer: the samples done up to this step."""
        self.update(step.k - self._k)
        self._k = step.k

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def manifest_content(scenario, contract, opts: RunOptions, mode: str) -> dict:
    return {
        "scenario": scenario.name,
        "scenario_source": str(getattr(scenario, "source", "") or ""),
        "scenario_data": scenario.to_dict(),
        "seed": scenario.run.seed,
        "mode": mode,
        "interface": opts.bus.describe() if opts.bus else f"{opts.transport} (in-process, lock-step)",
        "speed": opts.speed if opts.bus else None,
        "dut": opts.dut,
        "layout": contract.layout,
        "dbc": {contract.path.name: contract.sha256},
        "log": None if opts.results_only else opts.log_name,
        "faults": [],
        **opts.extra_manifest,
    }
