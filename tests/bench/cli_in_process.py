"""``imu-bench ARGS`` in the test's own process, with the result a subprocess would give.

``bench.cli.main.main`` is the function behind the console script: its return value is the exit
status, what it writes goes to stdout and stderr (read back through pytest's ``capsys``), and
argparse's refusals leave through ``SystemExit`` with their status. For tests about what a command
does (its refusals, its files), not about the process boundary: each module that uses it keeps at
least one real ``imu-bench`` process for the same contract.
"""

from __future__ import annotations

import subprocess


def bench_in_process(capsys, *args) -> subprocess.CompletedProcess:
    from bench.cli import main as cli

    argv = [str(a) for a in args]
    capsys.readouterr()
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse: its status and its one line, no traceback
        rc = e.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(["imu-bench", *argv], rc, out, err)
