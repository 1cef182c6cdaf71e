"""python-can's MF4 engine (asammdf) is loaded only by a program that meets MF4 (dbc.engines).

Structural, not timed: each program runs as itself in a fresh interpreter and reports its
``sys.modules`` at exit. The cost it saves (``import can`` 0.4 s on a host, about 3 s in a
user-mode Linux guest) is a figure of docs/performance.md, not a test's bound. Each check has
its negative control: a command line naming ``.mf4`` loads the engine, and a deferred engine is
restored before an MF4 log is opened, so MF4 still reads and writes (needs asammdf: the
``test`` extra has it).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest

HAS_ASAMMDF = importlib.util.find_spec("asammdf") is not None
needs_asammdf = pytest.mark.skipif(not HAS_ASAMMDF, reason="asammdf not installed (pip install imu-can-bench[mf4])")

# the program as itself (argv None, sys.argv its command line); at exit: what it had imported
AS_ITSELF = r"""
import atexit, json, runpy, sys
def report():
    e = sys.modules.get("asammdf", "absent")
    sys.__stdout__.write("\nMODULES " + json.dumps({"can": "can" in sys.modules,
        "asammdf": "deferred" if e is None else ("absent" if e == "absent" else "loaded")}) + "\n")
atexit.register(report)
sys.argv = sys.argv[1:]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""


def _as_itself(tmp_path, module: str, *argv: str) -> dict:
    p = subprocess.run([sys.executable, "-c", AS_ITSELF, module, *argv], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("MODULES ")]
    assert lines, (p.returncode, p.stdout[-2000:], p.stderr[-2000:])
    return {"status": p.returncode, **json.loads(lines[-1][len("MODULES "):]), "stderr": p.stderr}


@needs_asammdf
@pytest.mark.parametrize("module, argv", [
    ("emulator", ("--help",)),  # its parser builds python-can's bus flags: can is imported
    ("dut_shim", ("--help",)),
    ("bench.cli.main", ("run", "--help")),
])
def test_a_program_that_never_meets_mf4_loads_python_can_without_it(tmp_path, module, argv):
    r = _as_itself(tmp_path, module, *argv)
    assert r["status"] == 0, r
    assert r["can"] is True, r  # the probe sees python-can where it is imported
    assert r["asammdf"] == "deferred", r


@needs_asammdf
@pytest.mark.slow  # a whole (short) run with its MF4 log
def test_a_run_that_records_mf4_loads_the_engine_and_its_log_reads_back(tmp_path):
    out = tmp_path / "run"
    r = _as_itself(tmp_path, "bench.cli.main", "run", "paper-fig6-8", "--duration", "2", "--out", str(out),
                   "--log-format", ".mf4", "--quiet", "--no-plot")
    assert r["status"] == 0, r
    assert r["asammdf"] == "loaded", r
    import can

    frames = list(can.LogReader(str(out / "frames.mf4")))
    assert len(frames) == json.loads((out / "manifest.json").read_text())["frames_recorded"] > 0


RESTORE = r"""
import sys
from dbc.engines import defer_mf4_engine, deferred
assert defer_mf4_engine([]) and deferred()
import can
try:
    can.Logger("before.mf4")
    raise SystemExit("an MF4 writer while the engine is deferred")
except NotImplementedError:
    pass
from bench.run.recorder import require_mf4
require_mf4("log frames.mf4")          # what the recorder and the log reader call before MF4
assert not deferred()
sent = [can.Message(timestamp=1.0 + i, arbitration_id=0x100 + i, data=bytes([i, 2 * i])) for i in range(5)]
with can.Logger("after.mf4") as w:
    for m in sent:
        w(m)
got = list(can.LogReader("after.mf4"))
assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in sent], got
assert can.MF4Writer is can.io.logger.MESSAGE_WRITERS[".mf4"] is sys.modules["can.io.mf4"].MF4Writer
print("ok")
"""


@needs_asammdf
def test_a_deferred_engine_is_restored_before_an_mf4_log_is_opened(tmp_path):
    p = subprocess.run([sys.executable, "-c", RESTORE], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stdout + p.stderr


def test_only_a_program_itself_defers_and_never_over_an_imported_python_can():
    from dbc import engines

    # this test process has python-can (the suite imports it): deferring would change nothing
    import can  # noqa: F401

    assert engines.defer_mf4_engine([]) is False and not engines.deferred()
    assert engines.names_mf4(["run", "x", "--log-format", ".mf4"]) and engines.names_mf4(["replay", "A.MF4"])
    assert not engines.names_mf4(["run", "paper-fig6-8", "--log-format", ".log"])
