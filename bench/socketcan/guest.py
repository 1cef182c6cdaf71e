"""The guest side of the SocketCAN provider: the command server and the frame-rate probes.

Inside a user-mode Linux guest, ``python -m bench.socketcan.guest serve --spool DIR`` is the
first program the init script starts: it loads the CAN modules, creates the channels, then runs
the commands that host processes drop into ``DIR/cmd`` (see ``bench/socketcan/uml.py`` for the host
side and the protocol). The probes (``probe-send``, ``probe-recv``) are the python-can sender
and receivers of ``bench.perf.socketcan``'s rate measurements; ``probe-syscalls`` times the
system calls the bench makes per frame.

Stdlib only at import time and nothing else of ours: this runs before anything is set up.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence


def process_tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (from /proc), parents before children."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop(0)
        out.append(p)
        todo.extend(children.get(p, ()))
    return out


def signal_command(pid: int, sig: int) -> None:
    """Signal a command started in its own session: its process group; with SIGKILL also every
    descendant and their groups, so that children which started sessions of their own (the
    bench's runner does, for the emulator and the DUT shim) are not left running on the bus."""
    tree = process_tree(pid) if sig == signal.SIGKILL else [pid]
    for p in tree:
        try:
            if os.getpgid(p) == p:
                os.killpg(p, sig)  # once per group: a SIGINT delivered twice interrupts the cleanup
            elif sig == signal.SIGKILL:
                os.kill(p, sig)
        except (ProcessLookupError, PermissionError):
            pass


def first_line(text: str) -> str:
    for line in (text or "").splitlines():
        if line.strip():
            return line.strip()
    return ""


def private_open(path: Path) -> int:
    """A new file, mode 0600, refusing one that exists already or a symbolic link (O_EXCL|O_NOFOLLOW)."""
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)


def write_private(path: Path, data: bytes) -> None:
    """Write ``path`` atomically, mode 0600: a fresh temporary file (O_EXCL|O_NOFOLLOW, see
    :func:`private_open`), then rename, so a reader on the other side of hostfs sees all of it or
    nothing. The one private writer of the SocketCAN tier (bench.socketcan.trust re-exports it)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}.{os.urandom(4).hex()}")
    try:
        with os.fdopen(private_open(tmp), "wb") as f:
            f.write(data)
            f.flush()
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_json(path: Path, obj) -> None:
    """Write JSON privately and atomically (spool files carry command lines and environments)."""
    write_private(path, json.dumps(obj).encode())


def read_json(path: Path):
    try:
        with open(path) as f:
            return json.load(f)
    except (FileNotFoundError, ValueError):
        return None


class _Child:
    def __init__(self, cmd_id: str, run_dir: Path, proc: subprocess.Popen, out, err):
        self.cmd_id, self.run_dir, self.proc, self.out, self.err = cmd_id, run_dir, proc, out, err


def _guest_setup(spool: Path) -> dict:
    cfg = read_json(spool / "config.json")
    if cfg is None:
        raise RuntimeError(f"no readable {spool / 'config.json'}")

    def sh(*argv: str) -> None:
        r = subprocess.run(list(argv), capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)}: {first_line(r.stderr) or r.returncode}")

    for mod in cfg["modules"]:
        r = subprocess.run(["insmod", mod], capture_output=True, text=True)
        if r.returncode != 0 and "File exists" not in r.stderr:
            raise RuntimeError(f"insmod {mod}: {first_line(r.stderr) or r.returncode}")
    for name in ("rmem_default", "rmem_max", "wmem_default", "wmem_max"):
        Path(f"/proc/sys/net/core/{name}").write_text(f"{cfg['rmem_bytes']}\n")
    sh("ip", "link", "set", "dev", "lo", "up")
    for ch in cfg["channels"]:
        sh("ip", "link", "add", "dev", ch, "type", "vcan")
        sh("ip", "link", "set", "dev", ch, "mtu", str(cfg["mtu"]))
        sh("ip", "link", "set", "dev", ch, "txqueuelen", str(cfg["txqueuelen"]))
        sh("ip", "link", "set", "dev", ch, "up")
    return {"kernel": os.uname().release, "cpus": os.cpu_count(), "channels": cfg["channels"],
            "rmem_default": int(Path("/proc/sys/net/core/rmem_default").read_text())}


def guest_server(spool: Path, *, setup: bool = True, poll_s: float = 0.02) -> int:
    """The command server: run command files from ``spool/cmd``, signals from ``spool/sig``.

    Runs inside the guest (``python -m bench.socketcan.guest serve --spool DIR``); with
    ``setup=False`` it runs anywhere, which is how its protocol is tested on the host.
    """
    spool = Path(spool)
    info = _guest_setup(spool) if setup else {"kernel": os.uname().release, "cpus": os.cpu_count(), "channels": []}
    info["server_pid"] = os.getpid()
    children: dict[str, _Child] = {}
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.set_wakeup_fd(wake_w)
    atomic_write_json(spool / "ready.json", info)
    cmd_dir, sig_dir = spool / "cmd", spool / "sig"
    lease_s = (read_json(spool / "config.json") or {}).get("lease_s")
    next_lease_check = time.monotonic() + 1.0
    stopping = False
    while True:
        if lease_s and not stopping and time.monotonic() > next_lease_check:
            next_lease_check = time.monotonic() + 1.0
            try:
                age = time.time() - os.stat(spool / "lease").st_mtime
            except FileNotFoundError:
                age = math.inf
            if age > lease_s:  # the owner is gone: stop as if told to
                (spool / "shutdown").touch()
        for name in sorted(os.listdir(cmd_dir)):
            if not name.endswith(".json"):
                continue
            path = cmd_dir / name
            req = read_json(path)
            path.unlink(missing_ok=True)
            if req is None:
                continue
            cmd_id = name[: -len(".json")]
            run_dir = spool / "run" / cmd_id
            run_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
            try:
                out = open(private_open(run_dir / "stdout"), "wb")
                err = open(private_open(run_dir / "stderr"), "wb")
            except OSError as e:  # a planted output file: refuse to write through it
                atomic_write_json(run_dir / "started.json", {"error": f"{e.strerror}: {e.filename}", "errno": e.errno})
                continue
            try:
                proc = subprocess.Popen(req["argv"], stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                        env=req.get("env"), cwd=req.get("cwd"), start_new_session=True)
            except OSError as e:
                out.close()
                err.close()
                atomic_write_json(run_dir / "started.json",
                                   {"error": f"{e.strerror or e}: {e.filename or req['argv'][0]}", "errno": e.errno})
                continue
            children[cmd_id] = _Child(cmd_id, run_dir, proc, out, err)
            atomic_write_json(run_dir / "started.json", {"pid": proc.pid})
        for name in sorted(os.listdir(sig_dir)):
            if not name.endswith(".json"):
                continue
            path = sig_dir / name
            req = read_json(path)
            path.unlink(missing_ok=True)
            child = children.get((req or {}).get("id"))
            if child is not None and child.proc.poll() is None:
                signal_command(child.proc.pid, int(req["signal"]))
        for cmd_id, child in list(children.items()):
            rc = child.proc.poll()
            if rc is not None:
                for f in (child.out, child.err):
                    f.flush()
                    os.fsync(f.fileno())
                    f.close()
                atomic_write_json(child.run_dir / "exit.json", {"returncode": rc})
                del children[cmd_id]
        if not stopping and (spool / "shutdown").exists():
            stopping = True
            for child in children.values():
                signal_command(child.proc.pid, signal.SIGTERM)
            kill_at = time.monotonic() + 2.0
        if stopping:
            if not children:
                break
            if time.monotonic() > kill_at:
                for child in children.values():
                    signal_command(child.proc.pid, signal.SIGKILL)
        try:
            select.select([wake_r], [], [], poll_s)
            while os.read(wake_r, 512):
                pass
        except BlockingIOError:
            pass
    atomic_write_json(spool / "stopped", {"t": time.time()})
    return 0


def _probe_send(a: argparse.Namespace) -> int:
    import struct

    import can

    bus = can.Bus(interface="socketcan", channel=a.channel, fd=a.fd, receive_own_messages=False)
    period = 1.0 / a.rate
    pad = bytes(max(0, a.data_len - 4))
    late = []
    sent = 0
    try:
        t0 = time.perf_counter() + 0.02
        for i in range(a.count):
            due = t0 + i * period
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
                now = time.perf_counter()
            late.append(now - due)
            msg = can.Message(arbitration_id=a.id, data=struct.pack("<I", i) + pad, is_extended_id=False,
                              is_fd=a.fd)
            give_up = now + 1.0
            while True:  # ENOBUFS: retry to a deadline, never drop silently
                try:
                    bus.send(msg)
                    break
                except can.CanOperationError:
                    if time.perf_counter() > give_up:
                        raise
                    time.sleep(0.0005)
            sent += 1
        elapsed = time.perf_counter() - t0
    finally:
        bus.shutdown()
    late.sort()
    res = {"sent": sent, "achieved_hz": sent / elapsed if elapsed > 0 else 0.0,
           "late_p99_ms": late[min(len(late) - 1, math.ceil(0.99 * len(late)) - 1)] * 1e3,
           "late_max_ms": late[-1] * 1e3}
    if a.out:
        atomic_write_json(Path(a.out), res)
    return 0


def _probe_recv(a: argparse.Namespace) -> int:
    import struct

    import can

    bus = can.Bus(interface="socketcan", channel=a.channel, fd=a.fd,
                  can_filters=[{"can_id": a.id, "can_mask": 0x7FF, "extended": False}])
    Path(a.ready).touch()
    received = lost = 0
    expect = 0
    try:
        deadline = time.monotonic() + a.timeout
        while time.monotonic() < deadline:
            msg = bus.recv(timeout=a.idle if received else a.timeout)
            if msg is None:
                if received:
                    break
                continue
            seq = struct.unpack_from("<I", msg.data)[0]
            received += 1
            if seq > expect:
                lost += seq - expect
            expect = max(expect, seq + 1)
            if seq + 1 >= a.count:
                break
    finally:
        bus.shutdown()
    lost += max(0, a.count - expect)
    atomic_write_json(Path(a.out), {"received": received, "lost": lost})
    return 0


def _probe_syscalls(a: argparse.Namespace) -> int:
    """Microseconds per system call (best of 5 rounds of ``a.count``): the clock, an empty select
    and an empty recvmsg on a CAN_RAW socket (no CAN here: those two are left out)."""
    import socket

    res: dict = {}

    def best_us(f) -> float:
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter_ns()
            for _ in range(a.count):
                f()
            best = min(best, (time.perf_counter_ns() - t0) / a.count / 1e3)
        return best

    res["clock_gettime_us"] = best_us(time.monotonic)
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, 1)
        sock.bind((a.channel,))
    except (OSError, AttributeError):
        sock = None
    if sock is not None:
        def recv_empty() -> None:
            try:
                sock.recvmsg(72, 64, socket.MSG_DONTWAIT)
            except BlockingIOError:
                pass

        res["select_us"] = best_us(lambda: select.select([sock], [], [], 0))
        res["recvmsg_empty_us"] = best_us(recv_empty)
        sock.close()
    print(json.dumps(res))
    return 0


def main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.socketcan.guest")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("serve", help="the command server (inside the guest: with --spool from the init script)")
    g.add_argument("--spool", required=True, type=Path)
    g.add_argument("--no-setup", action="store_true", help="do not load modules or create channels (tests)")
    for name in ("probe-send", "probe-recv"):
        q = sub.add_parser(name)
        q.add_argument("--channel", required=True)
        q.add_argument("--count", type=int, required=True)
        q.add_argument("--id", type=int, default=0x123)
        q.add_argument("--fd", action="store_true")
        q.add_argument("--out")
        if name == "probe-send":
            q.add_argument("--rate", type=float, required=True)
            q.add_argument("--data-len", type=int, default=8)
        else:
            q.add_argument("--ready", required=True)
            q.add_argument("--timeout", type=float, default=60.0)
            q.add_argument("--idle", type=float, default=2.0)
    q = sub.add_parser("probe-syscalls", help="microseconds per system call (JSON on stdout)")
    q.add_argument("--channel", default="vcan0")
    q.add_argument("--count", type=int, default=2000)
    a = p.parse_args(argv)
    if a.cmd == "probe-syscalls":
        return _probe_syscalls(a)
    if a.cmd == "serve":
        return guest_server(a.spool, setup=not a.no_setup)
    if a.cmd == "probe-send":
        return _probe_send(a)
    return _probe_recv(a)


if __name__ == "__main__":
    from dbc.engines import defer_mf4_engine

    defer_mf4_engine(sys.argv[1:])  # python-can without its MF4 engine: these probes never meet MF4
    sys.exit(main(sys.argv[1:]))
