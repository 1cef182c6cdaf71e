"""One run: the lock-step frame loop (lockstep) and its in-memory transport (memory), the run in
process (runner) and across processes (processes), what both share (options, finalise, result: the typed RunResult), wiring a scenario
to the emulator and the DUT, buses, the recorder and the monitor (and its block-at-a-time form,
monitor_block), and the facts a run knows about itself.

``bench.run`` is also the library's ``run``: ``bench.run(scenario, opts)`` is
``bench.run.runner.run(scenario, opts)`` (the package is callable, so the name means the same
whatever was imported first); nothing heavy is imported until it is called.
"""

from __future__ import annotations

import sys
import types

__all__ = ["run"]


def run(scenario, opts):
    """``bench.run.runner.run``: run a scenario, write its artifacts, return its RunResult."""
    from bench.run.runner import run as run_scenario

    return run_scenario(scenario, opts)


class _RunPackage(types.ModuleType):
    def __call__(self, scenario, opts):
        return run(scenario, opts)


sys.modules[__name__].__class__ = _RunPackage
