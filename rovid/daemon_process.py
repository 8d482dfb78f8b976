"""The daemon as a child process on loopback: for ``rovid bench api`` and the tests.

``rovid --backend sim`` listening on ``<protocol>/127.0.0.1:<free port>``; it counts as up
once its liveliness token ``rovi/sim/alive`` answers.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import zenoh


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaemonProcess:
    """One daemon child. ``extra`` are more command-line flags; ``env`` adds environment
    variables (e.g. ``NOTIFY_SOCKET``); the journal and the daemon's log live in ``folder``."""

    def __init__(self, folder: Path, *extra: str, journal: Path | None = None, env: dict[str, str] | None = None,
                 protocol: str = "tcp"):
        self.port = free_port()
        self.endpoint = f"{protocol}/127.0.0.1:{self.port}"
        self.journal = journal or folder / "journal.sqlite"
        self.log = folder / f"daemon-{self.port}.log"
        self.args = [sys.executable, "-m", "rovid", "--backend", "sim", "--journal", str(self.journal),
                     "--listen", self.endpoint, "--preview-hz", "0", *extra]
        self.env = {**os.environ, **env} if env else None
        self.proc: subprocess.Popen[bytes] | None = None

    def launch(self, session: zenoh.Session, timeout: float = 60.0) -> None:
        """Start the child and wait until ``session`` sees its liveliness token."""
        with self.log.open("ab") as log:
            self.proc = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=log, env=self.env)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the daemon exited with {self.proc.returncode}: {self.log_tail()}")
            if list(session.liveliness().get("rovi/sim/alive", timeout=1.0)):
                return
            time.sleep(0.3)
        raise RuntimeError(f"the daemon did not come up within {timeout:g} s: {self.log_tail()}")

    def terminate(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> float:
        """Signal the child (killing it after ``timeout``); returns how long it took to exit [s]."""
        if self.proc is None or self.proc.poll() is not None:
            return 0.0
        t = time.monotonic()
        os.kill(self.proc.pid, sig)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return time.monotonic() - t

    def log_tail(self) -> str:
        return self.log.read_text(errors="replace")[-2000:] if self.log.exists() else ""
