"""The systemd unit (checked by ``systemd-analyze`` where it exists) and the sd_notify protocol
against real AF_UNIX datagram sockets, in-process and from the daemon subprocess."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from daemon_harness import DaemonProcess, sketch_on_sim
from rovid.control_loop import LoopConfig
from rovid.sd_notify import notify, watchdog_interval
from rovid.zenoh_config import zenoh_config

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "rovid.service"
SYSTEMD_ANALYZE = shutil.which("systemd-analyze")


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value (systemd allows a key more than once)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        if current is None or "=" not in line:
            raise ValueError(f"not a unit line: {raw!r}")
        key, value = line.split("=", 1)
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_unit(UNIT.read_text())


def _seconds(value: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*(ms|s|min)?", value)
    if not m:
        raise ValueError(f"not a simple time span: {value!r}")
    return float(m.group(1)) * {"ms": 1e-3, "s": 1.0, "min": 60.0, None: 1.0}[m.group(2)]


def test_unit_is_notify_with_watchdog_restart_and_a_dedicated_user(unit) -> None:
    s = {k: v[-1] for k, v in unit["Service"].items()}
    assert s["Type"] == "notify" and s["NotifyAccess"] == "main"
    assert 1.0 <= _seconds(s["WatchdogSec"]) <= 30.0
    assert s["Restart"] == "on-failure"
    assert s["User"] == "rovid" and s["Group"] == "rovid"
    assert 2.0 < _seconds(s["TimeoutStopSec"]) <= 10.0, "a little over the daemon's 2 s shutdown"
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def test_unit_hardening_keys(unit) -> None:
    s = unit["Service"]
    for key, value in [("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes"),
                       ("PrivateTmp", "yes"), ("StateDirectory", "rovid"), ("ProtectKernelTunables", "yes"),
                       ("ProtectKernelModules", "yes"), ("ProtectControlGroups", "yes"), ("RestrictSUIDSGID", "yes"),
                       ("LockPersonality", "yes"), ("SystemCallArchitectures", "native"), ("DevicePolicy", "closed")]:
        assert s.get(key) == [value], f"{key}={value}"
    assert "/var/lib/rovid" in " ".join(s["ReadWritePaths"]).split()
    assert s["CapabilityBoundingSet"] == [""], "no capabilities: RLIMIT_RTPRIO is enough for SCHED_FIFO"
    assert set(s["RestrictAddressFamilies"][0].split()) == {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK"}


def test_unit_allows_the_control_loops_realtime_priority(unit) -> None:
    s = unit["Service"]
    prio = LoopConfig().realtime_priority
    assert prio is not None and int(s["LimitRTPRIO"][-1]) >= prio, "sched_setscheduler(SCHED_FIFO, prio) needs RLIMIT_RTPRIO >= prio"
    assert s.get("RestrictRealtime", ["no"])[-1] == "no"
    denied = " ".join(v for v in s["SystemCallFilter"] if v.startswith("~"))
    assert "@resources" not in denied, "sched_setscheduler is in @resources"


def test_exec_start_is_a_daemon_command_line_rovid_parses(unit) -> None:
    from rovid.cli import build_parser

    argv = shlex.split(unit["Service"]["ExecStart"][-1])
    assert argv[0].endswith("/rovid")
    args = build_parser().parse_args(argv[1:])
    assert (args.command, args.backend, args.config, args.journal, args.zenoh_config) == (
        None, "real", "/etc/rovid/cell.toml", "/var/lib/rovid/journal.sqlite", "/etc/rovid/zenoh.json5")
    assert Path(args.journal).parent == Path("/var/lib/rovid"), "the journal lives in the StateDirectory"


def _unit_with_existing_binary(tmp_path: Path) -> Path:
    """The unit with ExecStart's binary replaced by this Python (verify checks that it exists)."""
    text = UNIT.read_text()
    argv0 = shlex.split(parse_unit(text)["Service"]["ExecStart"][-1])[0]
    path = tmp_path / "rovid.service"
    path.write_text(text.replace(f"ExecStart={argv0} ", f"ExecStart={sys.executable} -m rovid "))
    return path


@pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed (apt-get install systemd)")
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    unit = _unit_with_existing_binary(tmp_path)
    out = subprocess.run([SYSTEMD_ANALYZE, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "rovid.service" not in out.stdout + out.stderr, out.stdout + out.stderr


@pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed (apt-get install systemd)")
def test_systemd_analyze_security_exposure_is_low(tmp_path: Path) -> None:
    unit = _unit_with_existing_binary(tmp_path)
    out = subprocess.run([SYSTEMD_ANALYZE, "security", "--offline=yes", "--no-pager", str(unit)],
                         capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for rovid\.service: (\d+\.\d+)", out.stdout)
    if out.returncode != 0 and m is None:
        pytest.skip(f"this systemd-analyze has no offline security check: {out.stderr.strip()[:200]}")
    assert m is not None, out.stdout[-2000:]
    assert float(m.group(1)) <= 3.0, out.stdout


# -- sd_notify against real sockets ----------------------------------------------------------------

class NotifyListener:
    """A datagram socket standing in for systemd's notify socket; records (monotonic time, message)."""

    def __init__(self, address: str):
        self.env_value = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, str]] = []
        self.on_message = lambda message: None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "NotifyListener":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            message = data.decode()
            self.messages.append((time.monotonic(), message))
            self.on_message(message)

    def texts(self) -> list[str]:
        return [m for _, m in self.messages]

    def wait_for(self, message: str, timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if message in self.texts():
                return True
            time.sleep(0.01)
        return False


@pytest.fixture
def socket_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="rovid-sd-"))  # short: AF_UNIX paths are limited to 107 bytes
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_notify_to_a_path_socket(socket_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with NotifyListener(str(socket_dir / "notify")) as listener:
        monkeypatch.setenv("NOTIFY_SOCKET", listener.env_value)
        assert notify("READY=1") and notify("WATCHDOG=1") and notify("STATUS=cell sim: 1 arm(s)")
        assert listener.wait_for("STATUS=cell sim: 1 arm(s)")
    assert listener.texts() == ["READY=1", "WATCHDOG=1", "STATUS=cell sim: 1 arm(s)"]


def test_notify_to_an_abstract_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    with NotifyListener(f"@rovid-test-{os.getpid()}-{uuid.uuid4().hex[:8]}") as listener:
        monkeypatch.setenv("NOTIFY_SOCKET", listener.env_value)
        assert notify("READY=1")
        assert listener.wait_for("READY=1")


def test_notify_outside_systemd_or_to_a_dead_socket_is_false(socket_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert notify("READY=1") is False
    monkeypatch.setenv("NOTIFY_SOCKET", str(socket_dir / "nobody-listens"))
    assert notify("READY=1") is False, "like sd_notify(3): a failed notification never raises"


@pytest.mark.parametrize("usec, pid, expected", [
    ("5000000", None, 2.5),
    ("5000000", "self", 2.5),
    ("5000000", "other", None),
    (None, None, None),
    ("0", None, None),
    ("five", None, None),
])
def test_watchdog_interval_honours_watchdog_usec_and_pid(monkeypatch: pytest.MonkeyPatch, usec, pid, expected) -> None:
    for name, value in (("WATCHDOG_USEC", usec), ("WATCHDOG_PID", {"self": str(os.getpid()), "other": str(os.getpid() + 1)}.get(pid))):
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, value)
    assert watchdog_interval() == expected


def test_daemon_sends_ready_once_serving_then_watchdog_pings(tmp_path: Path, socket_dir: Path) -> None:
    answered_at_ready: list[bool] = []
    with NotifyListener(str(socket_dir / "notify")) as listener:
        d = DaemonProcess(tmp_path, "--skip-motion", env={"NOTIFY_SOCKET": listener.env_value, "WATCHDOG_USEC": "1000000"})

        def on_message(message: str) -> None:  # READY=1 must mean "a tablet can talk to me now"
            if message == "READY=1":
                with zenoh.open(zenoh_config(connect=[d.endpoint])) as s:
                    answered_at_ready.append(any(r.ok is not None for r in s.get("rovi/sim/jobs", timeout=5.0)))

        listener.on_message = on_message
        try:
            d.start()
            assert listener.wait_for("READY=1", timeout=10.0)
            time.sleep(2.2)
            ready = next(t for t, m in listener.messages if m == "READY=1")
            pings = [t for t, m in listener.messages if m == "WATCHDOG=1" and t > ready]
            assert not any(m == "WATCHDOG=1" for t, m in listener.messages if t < ready), "no pings before READY"
            assert len(pings) >= 3, f"WATCHDOG_USEC=1 s: a ping every 0.5 s, got {len(pings)} in 2.2 s"
            assert max(b - a for a, b in zip(pings, pings[1:])) < 1.0, "each ping within the watchdog period"
            assert answered_at_ready == [True], "the daemon answers queries as soon as it says READY=1"
            assert "STATUS=cell sim: 1 arm(s), 2 camera(s); idle; 0 queued" in listener.texts()
            job = d.submit(sketch_on_sim()[0])["job_id"]
            d.wait_state(job, ("succeeded",))
            assert listener.wait_for(f"STATUS=cell sim: 1 arm(s), 2 camera(s); xarm6: {job}; 0 queued", timeout=5.0), \
                "the status line names the running job"
        finally:
            d.stop()
        assert listener.wait_for("STOPPING=1", timeout=2.0), "SIGTERM: STOPPING=1"


@pytest.mark.parametrize("worker_alive", [True, False], ids=["threads-alive", "worker-died"])
def test_serve_pings_only_while_the_daemons_threads_live(socket_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        worker_alive: bool) -> None:
    """A daemon whose job thread died must stop pinging, so systemd's watchdog restarts it."""
    import signal

    from rovid.daemon import Daemon

    stop_worker = threading.Event()
    worker = threading.Thread(target=stop_worker.wait if worker_alive else (lambda: None), name="jobs", daemon=True)
    worker.start()
    if not worker_alive:
        worker.join()
    from rovid.journal import Journal

    daemon = Daemon.__new__(Daemon)  # serve() alone: no cell, no session; a journal to checkpoint
    daemon._stop, daemon._threads, daemon.journal = threading.Event(), [worker], Journal(tmp_path / "journal.sqlite")
    monkeypatch.setattr(daemon, "shutdown", lambda: None, raising=False)
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    with NotifyListener(str(socket_dir / "notify")) as listener:
        monkeypatch.setenv("NOTIFY_SOCKET", listener.env_value)
        monkeypatch.setenv("WATCHDOG_USEC", "200000")
        monkeypatch.delenv("WATCHDOG_PID", raising=False)
        timer = threading.Timer(0.8, daemon._stop.set)
        timer.start()
        try:
            daemon.serve()
        finally:
            timer.cancel()
            stop_worker.set()
            daemon.journal.close()
            for sig, handler in saved.items():
                signal.signal(sig, handler)
        time.sleep(0.1)
    pings = listener.texts().count("WATCHDOG=1")
    assert (pings >= 3) if worker_alive else (pings == 0), pings
