"""Robotiq 2F-85 / 2F-140 / Hand-E through the Robotiq URCap's socket on the UR controller.

The URCap listens on TCP port 63352 and speaks ASCII: ``SET POS 128 SPE 255 FOR 100 GTO 1\\n``
answers ``ack``; ``GET POS\\n`` answers ``POS 128``. Positions are 0 (open) .. 255 (closed),
speed and force 0..255. This is the protocol of ur_rtde's ``robotiq_gripper.py`` example.
Nothing here knows the arm; ``drivers.ur5`` owns an instance.
"""

from __future__ import annotations

import socket
from typing import Any, Callable

from drivers.clock import Clock, sleep_for
from drivers.errors import ConnectionLost, DriverError

STATUS_ACTIVE = 3  # STA
OBJ_MOVING = 0  # OBJ: 0 moving, 1 / 2 stopped on an object (opening / closing), 3 at the requested position


def open_socket(host: str, port: int, timeout: float) -> Any:
    """A connected TCP socket with ``timeout`` on every operation."""
    return socket.create_connection((host, port), timeout=timeout)


class RobotiqGripper:
    """One gripper behind the URCap socket. Positions here are raw 0..255."""

    def __init__(self, host: str, port: int, clock: Clock, *, timeout: float = 2.0,
                 socket_factory: Callable[[str, int, float], Any] = open_socket):
        self.host, self.port, self.timeout = host, port, timeout
        self._clock = clock
        self._socket_factory = socket_factory
        self._sock: Any = None

    @property
    def where(self) -> str:
        return f"Robotiq gripper at {self.host}:{self.port}"

    def connect(self) -> None:
        try:
            self._sock = self._socket_factory(self.host, self.port, self.timeout)
        except OSError as e:
            raise ConnectionLost(f"{self.where}: cannot connect ({e}); is the Robotiq URCap installed and the gripper "
                                 "plugged into the tool connector?") from e

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def activate(self, timeout: float = 5.0) -> None:
        """Activate (clears a gripper fault); returns when STA reports active."""
        if self.get("STA") == STATUS_ACTIVE:
            return
        self.set(ACT=0)
        self.set(ACT=1)
        self._wait(lambda: self.get("STA") == STATUS_ACTIVE, timeout, "activation")

    def move(self, position: int, speed: int, force: int, *, wait: bool, timeout: float = 5.0,
             tick: Callable[[], None] | None = None) -> int:
        """Go to raw ``position`` (0..255); with ``wait`` until the fingers stop, calling ``tick``
        while waiting (the arm driver kicks its watchdog there). Returns POS."""
        position, speed, force = (max(0, min(255, int(v))) for v in (position, speed, force))
        self.set(POS=position, SPE=speed, FOR=force, GTO=1)
        if wait:
            self._wait(lambda: self.get("PRE") == position, timeout, "the position request echo", tick)
            self._wait(lambda: self.get("OBJ") != OBJ_MOVING, timeout, "the fingers to stop", tick)
        return self.get("POS")

    def fault(self) -> int:
        """FLT: 0 = no fault (see the Robotiq manual for others)."""
        return self.get("FLT")

    # -- protocol ------------------------------------------------------------------------
    def set(self, **values: int) -> None:
        reply = self._ask("SET " + " ".join(f"{k} {int(v)}" for k, v in values.items()))
        if reply != "ack":
            raise DriverError(f"{self.where}: SET {values} answered {reply!r}, expected 'ack'")

    def get(self, variable: str) -> int:
        reply = self._ask(f"GET {variable}")
        parts = reply.split()
        if len(parts) != 2 or parts[0] != variable:
            raise DriverError(f"{self.where}: GET {variable} answered {reply!r}")
        return int(parts[1])

    def _ask(self, command: str) -> str:
        if self._sock is None:
            raise ConnectionLost(f"{self.where}: not connected")
        try:
            self._sock.sendall((command + "\n").encode("ascii"))
            data = self._sock.recv(1024)
        except OSError as e:
            raise ConnectionLost(f"{self.where}: {command!r} failed: {e}") from e
        if not data:
            raise ConnectionLost(f"{self.where}: the URCap closed the connection")
        return data.decode("ascii").strip()

    def _wait(self, done: Callable[[], bool], timeout: float, what: str, tick: Callable[[], None] | None = None) -> None:
        t_end = self._clock.now() + timeout
        while not done():
            if self._clock.now() >= t_end:
                raise DriverError(f"{self.where}: no {what} within {timeout} s")
            if tick is not None:
                tick()
            sleep_for(self._clock, 0.01)
