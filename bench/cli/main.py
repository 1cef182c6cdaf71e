"""The `imu-bench` command: a thin dispatcher, one module per sub-command.

Each sub-command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``, and may expose ``FLAGS``: the flag of each library field its errors name
(``{"start_s": "--start"}``). Errors that a user can cause are :class:`bench.errors.BenchError`
(and the dbc package's :class:`dbc.DbcError`); they become one line on stderr, the fields named by
their flags, and exit status 2.

A module is named after its command (``bench.cli.<NAME>``) and imports nothing heavy at its top:
a command line that starts with a command loads only that module and builds only its parser, and
``imu-bench --help`` reads every module's NAME and HELP without building any sub-command's
arguments (tests/bench/test_startup_imports.py: no python-can, cantools or matplotlib for
``--help``, ``oracle``, ``scenarios``, ``advise``). A new command is one line in COMMAND_MODULES.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from dbc import program

# sub-command modules, in the order `imu-bench --help` lists them
COMMAND_MODULES = (
    "bench.cli.run",
    "bench.cli.campaign",
    "bench.cli.oracle",
    "bench.cli.advise",
    "bench.cli.scenarios",
    "bench.cli.record",
    "bench.cli.gateway",
    "bench.cli.replay",
    "bench.cli.doctor",
    "bench.cli.vcan",
    "bench.cli.wiredoc",
    "bench.cli.perf",
    "bench.cli.compare",
)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser. Given the command line ``argv``, only the sub-command it names is loaded and
    built (``imu-bench oracle ...`` never imports, say, python-can for the bus flags of ``run``),
    and a command line that names none (``--help``, a typo) gets every sub-command by NAME and
    HELP only; without ``argv``, every sub-command with its arguments."""
    parser = program.Parser(prog="imu-bench", description="INS self-alignment test bench over CAN")
    program.add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=program.Parser)
    sub.required = True
    chosen = None if argv is None else _command_of(argv)
    mods = None
    if argv and argv[0] == chosen and f"bench.cli.{chosen}" in COMMAND_MODULES:  # a module is named after its command
        mod = importlib.import_module(f"bench.cli.{chosen}")
        mods = [mod] if mod.NAME == chosen else None
    for mod in mods or (importlib.import_module(m) for m in COMMAND_MODULES):  # light: NAME, HELP
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        if argv is None or mod.NAME == chosen:
            mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _flags=getattr(mod, "FLAGS", {}))
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not an option (the top-level
    options, -h, --help and --version, take no value); None if it names none."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    # signals first, before the heavy imports: from here on SIGINT / SIGTERM end in one line, 130 / 143
    from bench.sigguard import GUARD, NamedStdout

    real_stdout = sys.stdout
    sys.stdout = NamedStdout(real_stdout)

    def body(_signals) -> int:
        try:
            return _main(argv)
        finally:
            _quiet_stdout()

    try:
        return program.run_program("imu-bench", body, argv=argv, signals=GUARD)
    finally:
        if isinstance(sys.stdout, NamedStdout):
            sys.stdout = real_stdout


def _quiet_stdout() -> None:
    """After main: a full or closed stdout must not give 'Exception ignored' at exit."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass


def _main(argv: list[str] | None) -> int:
    from bench.errors import BenchError
    from bench.sigguard import flush_stdout, one_line
    import dbc

    program.silence_can_logger()
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(words).parse_args(words)
    try:
        status = int(args._run(args) or 0)
        flush_stdout()  # stdout on a full disk or /dev/full: an error now, not a traceback at exit
        return status
    except BenchError as err:  # the library names fields; the line names the sub-command's flags
        program.say(f"imu-bench: {err.with_flags(args._flags)}")
        return int(getattr(err, "exit_status", 2))
    except dbc.DbcError as err:
        program.say(f"imu-bench: {err}")
        return int(getattr(err, "exit_status", 2))
    except KeyboardInterrupt as sig:  # bench.sigguard.Interrupted (SIGINT or SIGTERM) or a bare KeyboardInterrupt
        name = getattr(sig, "signal_name", "SIGINT")
        program.say(f"imu-bench: interrupted by {name}")
        return int(getattr(sig, "exit_status", 130))
    except BrokenPipeError:  # output piped into head and the like
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except OSError as err:  # a file-system error the up-front checks could not foresee: one line, exit 2
        try:
            sys.stdout = open(os.devnull, "w")  # if stdout is what failed, do not fail again at exit
        except OSError:
            pass
        program.say(f"imu-bench: {one_line(err)}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
