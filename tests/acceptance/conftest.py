"""Acceptance runs: the whole chain (emulator -> frames -> DUT shim -> INS frames -> bench), in process."""

import copy
from pathlib import Path

import pytest

from bench.run import runner
from bench.report.artifacts import read_timeline
from bench.scenario import load_scenario, override


_CACHE: dict = {}  # per pytest process (xdist worker): (scenario, changes) -> (scenario, result, timeline)


def run_case(tmp_path: Path, name: str, changes: dict | None = None, **opts):
    """Run a shipped scenario with overrides; identical plain runs are made once per session.

    A cached run is handed out as deep copies of its result dict and timeline arrays (the scenario
    is immutable), so that no test sees what another did to its copy: the cache shares the run,
    never mutable state. Its run directory stays under the tmp_path of the test that first asked."""
    key = (name, repr(sorted((changes or {}).items()))) if not opts else None
    if key is not None and key in _CACHE:
        return _copy(_CACHE[key])
    out = _run(tmp_path, name, changes, **opts)
    if key is not None:
        _CACHE[key] = _copy(out)
    return out


def _copy(run):
    s, result, timeline = run
    return s, copy.deepcopy(result), copy.deepcopy(timeline)


def _run(tmp_path: Path, name: str, changes: dict | None = None, **opts):
    s = load_scenario(name)
    if changes:
        s = override(s, changes)
    out = runner.default_out_dir(s.name, root=tmp_path)  # a fresh directory per run: run dirs are never reused
    result = runner.run(s, runner.RunOptions(out_dir=out, plot=opts.pop("plot", False), **opts)).to_json()
    return s, result, read_timeline(out / "timeline.csv")


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """The paper's case as specified (issue 5's file) and with negligible quantisation (paper-fine).

    Only paper-fig6-8 draws its plot (test_plot_written reads that one; a plot is about 0.7 s of a
    3 s run). The tests that use these runs are one xdist group (test_paper.py), so under
    ``--dist loadgroup`` one worker makes them, not both."""
    d = tmp_path_factory.mktemp("paper")
    return {name: run_case(d, name, plot=name == "paper-fig6-8") for name in ("paper-fig6-8", "paper-fine", "paper-rise")}
