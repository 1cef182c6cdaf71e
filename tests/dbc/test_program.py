"""dbc.program, the three programs' edges: python-can's bus flags, the layout rule, the bus a
child process opens, atomic ready files, signals, and one-line errors.

No bus is opened except where said (virtual): the round trip compares the keyword arguments
each program would create its bus with, and :func:`dbc.program.open_bus` is shown to hand
exactly those to ``can.Bus`` (through python-can's ``create_bus_from_namespace``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import can
import pytest

import dbc
from bench.cli.main import build_parser as bench_parser
from bench.run.buses import BusSpec
from dbc import program
from dut_shim.cli import build_parser as shim_parser
from emulator.cli import build_parser as emulator_parser

ROOT = Path(__file__).resolve().parents[2]
TIMING = can.BitTiming(f_clock=8_000_000, brp=1, tseg1=5, tseg2=2, sjw=1, nof_samples=1)
TIMING_FD = can.BitTimingFd(f_clock=80_000_000, nom_brp=1, nom_tseg1=119, nom_tseg2=40, nom_sjw=40,
                            data_brp=1, data_tseg1=29, data_tseg2=10, data_sjw=10)


def parse_emulator(*argv):
    return emulator_parser().parse_args(["--config", "imu.json", *argv])


def parse_shim(*argv):
    return shim_parser().parse_args(["--config", "shim.json", *argv])


def parse_bench_run(*argv):
    return bench_parser().parse_args(["run", "static", *argv])


PARSERS = {"imu-emulator": parse_emulator, "dut-shim": parse_shim, "imu-bench run": parse_bench_run}


def child_kwargs(parse, argv):
    """The bus a child program would open for this command line (its own parser, its own rule)."""
    ns = parse(*argv)
    return program.bus_kwargs(ns, fd=program.bus_is_fd(ns, program.load_contract(ns)))


# ------------------------------------------------------------------- the flags

@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_program_takes_python_cans_bus_flags_and_ours(name, capsys):
    ns = PARSERS[name]("-i", "virtual", "-c", "ch0", "-b", "500000", "--fd", "--data-bitrate", "2000000",
                       "--timing", *program.timing_args(TIMING)[1:],
                       "--bus-kwargs", "rx_queue_size=64", "--bus-arg", "app_name=Bench")
    capsys.readouterr()  # python-can's --timing action prints the timing it parsed
    assert (ns.interface, ns.channel, ns.bitrate, ns.fd, ns.data_bitrate) == ("virtual", "ch0", 500000, True, 2000000)
    assert ns.timing == TIMING
    assert program.bus_kwargs(ns) == {"interface": "virtual", "channel": "ch0", "bitrate": 500000, "timing": TIMING,
                                      "fd": True, "data_bitrate": 2000000, "rx_queue_size": 64, "app_name": "Bench"}


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_omitted_flags_are_left_to_python_cans_configuration(name):
    ns = PARSERS[name]()
    # every attribute is there for the program's own code, none reaches the bus
    assert (ns.interface, ns.channel, ns.bitrate, ns.data_bitrate, ns.fd, ns.timing, ns.bus_arg) == (
        None, None, None, None, False, None, [])
    assert program.bus_kwargs(ns) == {}


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_any_interface_name_parses_and_a_bad_bitrate_is_one_line(name, capsys):
    assert PARSERS[name]("-i", "some-plugin-interface").interface == "some-plugin-interface"
    with pytest.raises(SystemExit) as exc:
        PARSERS[name]("-b", "fast")
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--bitrate must be a positive integer, got 'fast'" in err[0]


def test_bus_arg_values_are_cast_like_python_cans_config_and_bad_ones_are_one_line():
    ns = parse_shim("--bus-arg", "a=1", "--bus-arg", "b=true", "--bus-arg", "c=0.5", "--bus-arg", "d=x y",
                    "--bus-kwargs", "a=2", "e=z")
    assert program.bus_extra(ns) == {"a": 1, "b": True, "c": 0.5, "d": "x y", "e": "z"}  # --bus-arg wins
    with pytest.raises(program.UsageError, match=r"--bus-arg must be KEY=VALUE, got 'novalue'"):
        program.bus_kwargs(parse_shim("--bus-arg", "novalue"))


# ------------------------------------------------------------------- the layout rule

@pytest.mark.parametrize("argv,layout,fd", [
    ([], "classic", False),
    (["--fd"], "fd", True),
    (["--layout", "fd"], "fd", True),            # an FD layout opens the bus in FD mode, --fd or not
    (["--layout", "classic", "--fd"], "classic", True),  # classic frames on an FD bus
    (["--layout", "classic"], "classic", False),
])
@pytest.mark.parametrize("parse", [parse_emulator, parse_shim], ids=["imu-emulator", "dut-shim"])
def test_one_layout_rule_in_both_programs(parse, argv, layout, fd):
    ns = parse(*argv)
    contract = program.load_contract(ns)
    assert program.layout_name(ns) == layout and contract.layout == layout
    assert program.bus_is_fd(ns, contract) is fd
    assert program.bus_kwargs(ns, fd=program.bus_is_fd(ns, contract)).get("fd", False) is fd


def test_the_python_can_floor_has_can_cli():
    # can.cli (add_bus_arguments, create_bus_from_namespace) first shipped in python-can 4.6.0
    text = (ROOT / "pyproject.toml").read_text()
    assert '"python-can>=4.6"' in text
    import can.cli

    assert callable(can.cli.add_bus_arguments) and callable(can.cli.create_bus_from_namespace)


def test_the_layouts_are_the_contracts():
    assert program.LAYOUTS == tuple(dbc.LAYOUTS)


# ------------------------------------------------------------------- the bus a child opens

SPECS = [
    BusSpec("virtual", "bench-1"),
    BusSpec("socketcan", "vcan0", fd=True),
    BusSpec("pcan", "PCAN_USBBUS1", bitrate=500_000),
    BusSpec("pcan", "PCAN_USBBUS1", bitrate=500_000, data_bitrate=2_000_000, fd=True),
    BusSpec("kvaser", "0", bitrate=1_000_000, data_bitrate=4_000_000, fd=False),  # a data bit rate waits for FD
    BusSpec("vector", "1", bitrate=500_000, extra={"app_name": "MyCanApp", "serial": 1234, "receive_own_messages": True,
                                                   "rx_queue_size": 0.5, "note": "two words"}),
    BusSpec("ixxat", "0", timing=TIMING),
    BusSpec("pcan", "PCAN_USBBUS1", fd=True, timing=TIMING_FD, extra={"auto_reset": False}),
    BusSpec(None, None, bitrate=250_000),  # interface and channel from python-can's configuration
]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.describe() + ("-fd" if s.fd else ""))
@pytest.mark.parametrize("child", [parse_emulator, parse_shim], ids=["imu-emulator", "dut-shim"])
@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_cli_args_give_the_child_the_parents_bus(spec, child, layout, capsys):
    # as bench.run.processes spawns them: the spec's flags (FD mode added for an FD layout) and --layout
    import dataclasses

    parent = dataclasses.replace(spec, fd=spec.fd or layout == "fd")
    argv = [*parent.cli_args(), "--layout", layout]
    assert child_kwargs(child, argv) == parent.bus_kwargs()
    capsys.readouterr()


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.describe())
def test_a_spec_from_the_benchs_flags_is_the_bus_the_flags_name(spec, capsys):
    ns = parse_bench_run(*spec.cli_args())
    capsys.readouterr()
    assert BusSpec.from_args(ns) == spec
    assert BusSpec.from_args(ns).bus_kwargs() == program.bus_kwargs(ns)


def test_open_bus_hands_exactly_those_kwargs_to_can_bus(monkeypatch):
    seen = []
    monkeypatch.setattr(can, "Bus", lambda **kw: seen.append(kw) or "bus")
    spec = SPECS[5]
    assert program.open_bus(spec.bus_kwargs(), receive_own_messages=False) == "bus"
    # python-can's create_bus_from_namespace: its single_handle, then ours, then the flags'
    assert seen == [{"single_handle": True, **spec.bus_kwargs()}]
    seen.clear()
    program.open_bus({}, can_filters=[{"can_id": 1, "can_mask": 0x7FF}])
    assert seen == [{"single_handle": True, "can_filters": [{"can_id": 1, "can_mask": 0x7FF}]}]


def test_omitted_flags_come_from_python_cans_environment(monkeypatch):
    ch = f"program-env-{uuid.uuid4().hex[:8]}"
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", ch)
    bus = program.open_bus(program.bus_kwargs(parse_shim()))
    try:
        assert isinstance(bus, can.interfaces.virtual.VirtualBus) and bus.channel_info == f"Virtual bus channel {ch}"
    finally:
        bus.shutdown()


def test_a_bus_that_cannot_be_opened_is_one_line_naming_it():
    with pytest.raises(program.BusOpenError) as exc:
        program.open_bus({"interface": "no-such-interface", "channel": "x"})
    assert str(exc.value).startswith("cannot open CAN bus, interface 'no-such-interface' channel 'x': ")
    assert "\n" not in str(exc.value) and isinstance(exc.value, program.UsageError)


# ------------------------------------------------------------------- files

def test_write_atomic_replaces_or_leaves_the_old_file(tmp_path):
    target = tmp_path / "ready"
    target.write_text("old\n")

    with pytest.raises(TypeError):
        program.write_atomic(target, 42)  # the write fails: old file kept, no temporary left
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["ready"]
    program.write_atomic(target, "new\n")
    assert target.read_text() == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["ready"]


def test_a_ready_file_that_cannot_be_written_is_a_usage_error(tmp_path):
    program.write_ready_file(tmp_path / "r", "123")
    assert (tmp_path / "r").read_text() == "123\n"
    with pytest.raises(program.UsageError, match=r"^--ready-file .*/missing/r: cannot write: No such file"):
        program.write_ready_file(tmp_path / "missing" / "r", "1")


# ------------------------------------------------------------------- signals and one-line errors

@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signals_raise_outside_a_deferred_section_and_set_a_flag_inside(sig, status):
    before = signal.getsignal(sig)
    s = program.Signals().install()
    try:
        with s.deferred():
            os.kill(os.getpid(), sig)
            assert s.caught == signal.Signals(sig).name and s.stop.is_set() and s.exit_status == status
        with pytest.raises(program.Interrupted) as exc:
            s.check()
        assert exc.value.exit_status == status and isinstance(exc.value, KeyboardInterrupt)
        with pytest.raises(program.Interrupted):
            os.kill(os.getpid(), sig)
    finally:
        s.uninstall()
    assert signal.getsignal(sig) is before


@pytest.mark.parametrize("raise_,status,line", [
    (program.UsageError("--config x: cannot read"), 2, "prog: --config x: cannot read"),
    (dbc.ContractError("DBC file not found: /x.dbc"), 2, "prog: DBC file not found: /x.dbc"),
    (FileNotFoundError(2, "No such file or directory", "/nope"), 2, "prog: /nope: No such file or directory"),
    (program.Interrupted("SIGTERM"), 143, "prog: interrupted by SIGTERM, at start-up"),
])
def test_run_program_turns_known_errors_and_interrupts_into_one_line(capsys, raise_, status, line):
    before = signal.getsignal(signal.SIGINT)

    def body(signals):
        assert signal.getsignal(signal.SIGINT) != before  # the program's handlers are in place
        raise raise_

    assert program.run_program("prog", body, argv=[], on_interrupt=lambda sig: ", at start-up") == status
    assert capsys.readouterr().err.splitlines() == [line]
    assert signal.getsignal(signal.SIGINT) is before  # in-process: the caller's handlers back


def test_a_signal_while_a_module_creates_a_class_is_still_an_interrupt(capsys):
    # Python < 3.12 wraps what __set_name__ raises (a dataclass's Field, mid-import) in a RuntimeError;
    # the signal's Interrupted is its __cause__. Made here the way CPython makes it, on any version.
    class Trap:
        def __set_name__(self, owner, name):
            raise program.Interrupted("SIGTERM")

    def body(signals):
        try:
            type("BusSpec", (), {"extra": Trap()})
        except RuntimeError:
            raise
        except program.Interrupted as sig:  # Python >= 3.12: not wrapped
            raise RuntimeError("Error calling __set_name__ on 'Trap' instance 'extra' in 'BusSpec'") from sig
        raise AssertionError("__set_name__ was not called")

    assert program.run_program("prog", body, argv=[], on_interrupt=lambda sig: ", at start-up") == 143
    assert capsys.readouterr().err.splitlines() == ["prog: interrupted by SIGTERM, at start-up"]


def test_a_runtime_error_of_its_own_is_not_taken_for_an_interrupt():
    def body(signals):
        raise RuntimeError("a bug")

    with pytest.raises(RuntimeError, match="a bug"):
        program.run_program("prog", body, argv=[])


def test_silencing_pythons_cans_logger_is_idempotent():
    import logging

    program.silence_can_logger()
    program.silence_can_logger()
    log = logging.getLogger("can")
    assert log.propagate is False and sum(isinstance(h, logging.NullHandler) for h in log.handlers) == 1


@pytest.mark.parametrize("module", ["emulator.cli", "dut_shim.cli", "bench.sigguard", "bench.cli.main", "dbc.program"])
def test_the_programs_edges_import_nothing_heavy(module):
    # each program installs its handlers before python-can, cantools and numpy are loaded: the
    # module with its main() adds none of them to what its package's __init__ already loads
    # (dut_shim's and bench's load nothing heavy; emulator's __init__ loads numpy and python-can)
    heavy = {"can", "cantools", "numpy", "dbc.codec", "dbc.contract"}
    package = module.split(".")[0]
    code = (f"import sys, json, {package}; before = set(sys.modules); import {module}; "
            f"print(json.dumps(sorted((set(sys.modules) - before) & {heavy!r})))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       cwd=str(ROOT), env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0 and json.loads(r.stdout) == [], r.stdout + r.stderr
