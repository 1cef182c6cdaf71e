"""`imu-bench perf [--quick] [--json FILE]`: the benchmark table (figures and ratios vs baselines)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

NAME = "perf"
HELP = "run the benchmarks: every figure with a baseline measured in the same run, as a table"


def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true", help="a reduced set that runs in under a minute (smoke test)")
    p.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    p.add_argument("--only", default=None, help="comma-separated cases: codec,emulator,end_to_end,shim,pacing,memory,socketcan")


def run(args) -> int:
    from bench import perf
    from bench.errors import InputError

    only = None
    if args.only:
        only = [x.strip() for x in args.only.split(",") if x.strip()]
        bad = [x for x in only if x not in perf.CASES]
        if bad:
            raise InputError(f"--only: unknown case {bad[0]!r} (cases: {', '.join(perf.CASES)})")
    rows = perf.run_all(args.quick, only, log=lambda s: print(s, file=sys.stderr))
    print(perf.format_table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0
