"""The `imu-bench` command: a thin dispatcher, one module per sub-command.

Each sub-command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``. Errors that a user can cause are :class:`bench.errors.BenchError` (and
the dbc package's :class:`dbc.DbcError`); they become one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

# sub-command modules, in the order `imu-bench --help` lists them
COMMAND_MODULES = (
    "bench.cmd_run",
    "bench.cmd_oracle",
    "bench.cmd_scenarios",
    "bench.cmd_record",
    "bench.cmd_replay",
    "bench.cmd_doctor",
    "bench.cmd_vcan",
    "bench.cmd_wiredoc",
    "bench.cmd_perf",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line with exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="imu-bench", description="INS self-alignment test bench over CAN")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for modname in COMMAND_MODULES:
        mod = importlib.import_module(modname)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from bench.errors import BenchError
    import dbc

    # python-can logs a warning before raising on a bus it cannot open; the raised error is our one line
    logging.getLogger("can").addHandler(logging.NullHandler())
    logging.getLogger("can").propagate = False
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (BenchError, dbc.DbcError) as err:
        print(f"imu-bench: {err}", file=sys.stderr)
        return int(getattr(err, "exit_status", 2))
    except KeyboardInterrupt:
        print("imu-bench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head and the like
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
