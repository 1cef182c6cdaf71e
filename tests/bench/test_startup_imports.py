"""The light commands stay light: `imu-bench --help`, `oracle`, `scenarios` and `advise` never
import python-can, cantools or matplotlib (issue 19: each <= 0.3 s; `import can` alone costs
about 0.9 s where asammdf is installed). Structural, not timed: each command runs in a fresh
interpreter and the test reads its ``sys.modules``. The times are `imu-bench perf`'s rows
(bench/perf/startup.py).

The probe itself can fail: `imu-bench run --help` builds python-can's bus flags, so there the
same probe must find ``can`` (the negative control).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("can", "cantools", "matplotlib", "asammdf")

PROBE = r"""
import contextlib, io, json, sys
from bench.cli.main import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
    try:
        status = main(sys.argv[1:])
    except SystemExit as exc:  # --help ends in SystemExit(0)
        status = exc.code
heavy = [m for m in %r if m in sys.modules]
print(json.dumps({"status": status, "heavy": heavy, "out": out.getvalue()[:2000]}))
""" % (HEAVY,)


def _probe(tmp_path, *argv: str) -> dict:
    p = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.splitlines()[-1])


@pytest.mark.parametrize("argv", [
    ("--help",),
    ("oracle", "paper-fig6-8"),
    ("oracle", "paper-fd", "--json", "--terms"),
    ("scenarios",),
    ("scenarios", "--keys"),
    pytest.param(("advise", "paper-fig6-8", "--heading-mrad", "5"), marks=pytest.mark.slow),  # its 40 evaluations: seconds
    ("oracle", "--help"),
], ids=lambda a: " ".join(a) if isinstance(a, tuple) else None)
def test_light_command_imports_nothing_heavy(tmp_path, argv):
    r = _probe(tmp_path, *argv)
    assert r["status"] in (0, None), r
    assert r["out"], "the command printed nothing: it did not run"
    assert r["heavy"] == [], f"imu-bench {' '.join(argv)} imported {r['heavy']}"


def test_probe_sees_python_can_where_it_is_imported(tmp_path):
    # run's parser has python-can's own bus flags (can.cli): the probe must see can there
    r = _probe(tmp_path, "run", "--help")
    assert r["status"] == 0 and "usage: imu-bench run" in r["out"], r
    assert "can" in r["heavy"], r
