"""The pytest fixtures of the SocketCAN tier, registered by ``bench.pytest_plugin`` (``imu_can_bench``).

- the marker ``socketcan``: the test needs a kernel SocketCAN stack. A marked test uses the
  session below automatically, so it skips (or fails in CI) with the reason when none can be had;
- ``socketcan_session`` (session scope): a :class:`bench.socketcan.session.SocketCANSession` with
  ``vcan0`` and ``vcan1`` up, natively or inside one user-mode Linux guest booted for the whole
  test session. Its state directory (the guest's spool, console and XSTATE shim) is a fresh
  directory of pytest's ``tmp_path_factory``, never the shared default of ``imu-bench vcan up``,
  so a guest left running by something else cannot change a test's result; the guest is halted
  when the test session ends. With a real interface configured (below) it is a host session;
- ``socketcan_channel``: the :class:`CanChannel` the bench should use: ``vcan0`` from the
  provider, or the real interface named by ``--can-interface``/``IMU_BENCH_CAN_INTERFACE``
  (``config`` takes python-can's own configuration: ``~/.canrc``, ``can.ini``, ``CAN_*``);
- ``run_scenario``: runs ``imu-bench run SCENARIO -i IF -c CH --speed S --out DIR --json FILE``
  where the channel lives and returns a :class:`ScenarioRun` with the parsed ``result.json``.

Outside CI a missing SocketCAN stack skips with the reason; with ``CI=true`` it fails, unless
``IMU_BENCH_ALLOW_NO_SOCKETCAN=1`` opts out. The provider never runs apt-get unless asked:
``IMU_BENCH_INSTALL=1`` or ``--socketcan-install`` (``make test`` and ``.ci/run`` ask). Nothing
heavy is imported until a fixture is used.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pytest

from bench import socketcan
from bench.errors import SocketCANUnavailable

ENV_CI = "CI"
ENV_ALLOW_NONE = "IMU_BENCH_ALLOW_NO_SOCKETCAN"
ENV_PROVIDER = "IMU_BENCH_SOCKETCAN"
ENV_INTERFACE = "IMU_BENCH_CAN_INTERFACE"
ENV_CHANNEL = "IMU_BENCH_CAN_CHANNEL"
ENV_BITRATE = "IMU_BENCH_CAN_BITRATE"
ENV_INSTALL = "IMU_BENCH_INSTALL"  # 1: the socketcan_session fixture may run apt-get (make test, CI)

MARKER = "socketcan"
PROVIDER_CHANNELS = ("vcan0", "vcan1")
_TRUE = ("1", "true", "yes", "on")


GUEST_HOST_NICE = -10
"""The test session's user-mode Linux guest runs at this niceness on the host where permitted (root):
its paced runs share the host with the rest of a test suite (measured beside the suite's other xdist
worker: transmitter lateness p99 66 ms at 1x at the default niceness), and the tests judge them."""


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("imu-can-bench", "imu-can-bench SocketCAN tier")
    group.addoption("--socketcan-provider", choices=("auto", "native", "uml"), default=None,
                    help=f"where the SocketCAN channels come from (default: ${ENV_PROVIDER} or auto: "
                         "native vcan if the kernel has it, else a user-mode Linux guest)")
    group.addoption("--can-interface", default=None,
                    help=f"a real python-can interface for the HIL fixtures instead of the provider's vcan0 "
                         f"(default: ${ENV_INTERFACE}); 'config' reads python-can's configuration")
    group.addoption("--can-channel", default=None, help=f"channel of --can-interface (default: ${ENV_CHANNEL})")
    group.addoption("--can-bitrate", default=None, type=int,
                    help=f"bitrate of --can-interface in bit/s (default: ${ENV_BITRATE})")
    group.addoption("--socketcan-install", action="store_true", default=False,
                    help=f"let the provider apt-get install user-mode-linux, kmod, can-utils when missing "
                         f"(root on Debian; default: ${ENV_INSTALL}=1, else never)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", f"{MARKER}: needs a real kernel SocketCAN stack (native vcan or user-mode Linux); "
                   "uses the socketcan_session fixture, skips outside CI / fails in CI when none")


@pytest.fixture(autouse=True)
def _imu_bench_socketcan_marker(request: pytest.FixtureRequest) -> None:
    """Tests marked ``socketcan`` get the provider session, hence its skip-or-fail policy."""
    if request.node.get_closest_marker(MARKER) is not None:
        request.getfixturevalue("socketcan_session")


@dataclasses.dataclass(frozen=True)
class CanChannel:
    """A python-can interface and channel for the bench's ``-i``/``-c``/``-b`` options."""

    interface: str
    channel: str
    bitrate: int | None = None
    from_provider: bool = True  # True: a vcan channel of the SocketCAN provider

    def cli_args(self) -> list[str]:
        args = ["-i", self.interface, "-c", self.channel]
        if self.bitrate is not None:
            args += ["-b", str(self.bitrate)]
        return args

    def bus_kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.bitrate is not None:
            kw["bitrate"] = self.bitrate
        return kw

    def __str__(self) -> str:
        return self.channel


def _option_or_env(config: pytest.Config, option: str, env: str) -> str | None:
    value = config.getoption(option)
    if value is None:
        value = os.environ.get(env) or None
    return None if value is None else str(value)


def real_channel_from_config(config: pytest.Config) -> CanChannel | None:
    """The real interface the user asked for, or None to use the provider's vcan0."""
    interface = _option_or_env(config, "can_interface", ENV_INTERFACE)
    if interface is None:
        return None
    channel = _option_or_env(config, "can_channel", ENV_CHANNEL)
    bitrate_text = _option_or_env(config, "can_bitrate", ENV_BITRATE)
    if interface == "config":
        import can.util

        try:
            cfg = can.util.load_config()
        except Exception as err:  # python-can raises CanInterfaceNotImplementedError, ValueError, ...
            raise pytest.UsageError(f"{ENV_INTERFACE}=config: python-can configuration unusable: {err}") from err
        interface = cfg.get("interface")
        channel = channel or (None if cfg.get("channel") is None else str(cfg["channel"]))
        if bitrate_text is None and cfg.get("bitrate") is not None:
            bitrate_text = str(cfg["bitrate"])
        if not interface:
            raise pytest.UsageError(f"{ENV_INTERFACE}=config: python-can's configuration names no interface "
                                    "(set CAN_INTERFACE or 'interface' in ~/.canrc / can.ini)")
    if not channel:
        raise pytest.UsageError(f"{ENV_INTERFACE}={interface}: a channel is needed "
                                f"(--can-channel or {ENV_CHANNEL}), got none")
    bitrate = None
    if bitrate_text is not None:
        try:
            bitrate = int(bitrate_text)
        except ValueError:
            raise pytest.UsageError(f"{ENV_BITRATE} must be an integer bit rate, got {bitrate_text!r}") from None
        if bitrate <= 0:
            raise pytest.UsageError(f"{ENV_BITRATE} must be > 0, got {bitrate}")
    return CanChannel(interface=interface, channel=channel, bitrate=bitrate, from_provider=False)


def _unavailable(reason: str) -> None:
    """Skip, or fail in CI unless the opt-out is set; never returns."""
    in_ci = os.environ.get(ENV_CI, "").strip().lower() in _TRUE
    allowed = os.environ.get(ENV_ALLOW_NONE, "").strip().lower() in _TRUE
    if in_ci and not allowed:
        pytest.fail(f"SocketCAN tier required in CI ({ENV_CI}=true) but unavailable: {reason} "
                    f"(set {ENV_ALLOW_NONE}=1 to skip instead)", pytrace=False)
    pytest.skip(f"no SocketCAN: {reason}")


@pytest.fixture(scope="session")
def socketcan_session(pytestconfig: pytest.Config, tmp_path_factory: pytest.TempPathFactory):
    """The SocketCAN provider for the whole test session (channels ``vcan0``, ``vcan1``), its state
    in a directory of this test session's own (``tmp_path_factory``); halted at the session's end."""
    if real_channel_from_config(pytestconfig) is not None:
        with socketcan.HostSession(work_dir=tmp_path_factory.mktemp("socketcan-host")) as host:
            yield host
        return
    want = _option_or_env(pytestconfig, "socketcan_provider", ENV_PROVIDER) or "auto"
    if want not in ("auto", "native", "uml"):
        raise pytest.UsageError(f"{ENV_PROVIDER} must be auto, native or uml, got {want!r}")
    install = bool(pytestconfig.getoption("socketcan_install")) or \
        os.environ.get(ENV_INSTALL, "").strip().lower() in _TRUE
    try:
        session = socketcan.SocketCANSession(PROVIDER_CHANNELS, kind=None if want == "auto" else want,
                                             install=install, work_dir=tmp_path_factory.mktemp("vcan-state"),
                                             host_nice=GUEST_HOST_NICE)
    except SocketCANUnavailable as err:
        _unavailable(str(err))
    try:
        try:
            session.start()
        except SocketCANUnavailable as err:
            _unavailable(str(err))
        yield session
    finally:
        session.close()  # halts the guest (or deletes the native channels it created), also after a failed start


@pytest.fixture(scope="session")
def socketcan_channel(pytestconfig: pytest.Config, socketcan_session) -> CanChannel:
    """The channel the bench uses: the provider's ``vcan0`` or the configured real interface."""
    real = real_channel_from_config(pytestconfig)
    if real is not None:
        return real
    return CanChannel(interface="socketcan", channel=socketcan_session.channels[0])


@dataclasses.dataclass
class ScenarioRun:
    """One ``imu-bench run``: exit status, output, and the parsed ``result.json`` (None if absent)."""

    argv: list[str]
    returncode: int
    stdout: str
    stderr: str
    out_dir: Path
    json_path: Path
    result: dict | None

    @property
    def verdict(self) -> str | None:
        return None if self.result is None else self.result.get("verdict")

    @property
    def inconclusive(self) -> bool:
        """The bench could not judge the DUT (exit status 3); ``reasons`` says why."""
        return self.verdict == "inconclusive"

    @property
    def reasons(self) -> list[str]:
        return [] if self.result is None else list(self.result.get("reasons") or [])

    def artifact(self, key: str) -> Path:
        """Path of an artifact named in ``result.json`` (``log``, ``timeline``, ``plot``, ``manifest``)."""
        if self.result is None:
            raise AssertionError(f"no result.json (exit status {self.returncode}): {self.stderr.strip()}")
        try:
            value = self.result["artifacts"][key]
        except (KeyError, TypeError):
            raise AssertionError(f"result.json names no artifact {key!r}") from None
        p = Path(value)
        return p if p.is_absolute() else self.out_dir / p


@pytest.fixture
def run_scenario(socketcan_session, socketcan_channel: CanChannel, tmp_path: Path) -> Callable[..., ScenarioRun]:
    """``run_scenario(scenario, speed=1.0, args=(), timeout_s=900.0) -> ScenarioRun``.

    Runs ``imu-bench run`` (the current interpreter's ``bench.cli.main``) where the channel exists:
    inside the user-mode Linux guest when the provider is one, else on this host. ``scenario``
    is a shipped scenario name or a TOML path; ``args`` are extra ``imu-bench run`` options.
    """
    counter = iter(range(1, 1_000_000))

    def run(scenario: str | os.PathLike, *, speed: float = 1.0, args: Sequence[str] = (),
            timeout_s: float = 900.0, env: Mapping[str, str] | None = None) -> ScenarioRun:
        if not speed > 0:
            raise ValueError(f"run_scenario speed must be > 0, got {speed!r}")
        n = next(counter)
        out_dir = tmp_path / f"run{n}"
        json_path = tmp_path / f"run{n}-result.json"
        argv = [sys.executable, "-m", "bench.cli.main", "run", os.fspath(scenario), *socketcan_channel.cli_args(),
                "--speed", repr(float(speed)), "--out", str(out_dir), "--json", str(json_path), *args]
        done = socketcan_session.run(argv, timeout_s=timeout_s, env=None if env is None else dict(env))
        result = None
        if json_path.exists():
            result = json.loads(json_path.read_text())
        return ScenarioRun(argv=argv, returncode=done.returncode, stdout=done.stdout, stderr=done.stderr,
                           out_dir=out_dir, json_path=json_path, result=result)

    return run
