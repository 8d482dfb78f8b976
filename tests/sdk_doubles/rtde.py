"""Doubles of ur_rtde's ``RTDEControlInterface``, ``RTDEReceiveInterface`` and ``DashboardClient``,
and of the Robotiq URCap socket, over one simulated UR controller.

Like ur_rtde 1.6: commands return ``bool``; a call on a dropped link raises ``RuntimeError``;
``initPeriod()`` returns a ``datetime.timedelta`` stamp and ``waitPeriod(stamp)`` sleeps until
one RTDE cycle after it; ``setWatchdog(f)`` arms the URScript watchdog, which stops the control
program when no command (or ``kickWatchdog``) arrives for 1/f s; a protective stop sets safety
mode 3, stops the program, and the Dashboard refuses to unlock it within 5 s.
"""

from __future__ import annotations

import datetime
from typing import Any

import numpy as np

from drivers.poses import matrix_to_rotvec, rotvec_to_matrix

HOME_TCP = [0.4, -0.1, 0.35, 0.0, 3.14159, 0.0]  # m, rotation vector: tool down
HOME_Q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]


class FakeURController:
    """The simulated UR5 controller; ``calls`` logs every SDK call as (name, args)."""

    def __init__(self, clock: Any, frequency: float = 125.0):
        self.clock = clock
        clock.listeners.append(self.advance)
        self.frequency = frequency
        self.calls: list[tuple[str, tuple]] = []
        self.link_up = True
        self.reachable = True
        self.tcp = np.array(HOME_TCP, dtype=float)
        self.q = np.array(HOME_Q)
        self.qd = np.zeros(6)
        self.target: np.ndarray | None = None
        self.lookahead = 0.1
        self.safety_mode = 1
        self.robot_mode = 7
        self.program_running = True
        self.watchdog_hz = 0.0
        self.last_input = clock.now()
        self.protective_stop_at = -1e9
        self.tcp_offset: list[float] | None = None
        self.payload: tuple[float, list[float]] | None = None
        self.parts: list[Any] = []

    def log(self, name: str, *args: Any) -> None:
        self.calls.append((name, args))

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def input_update(self) -> None:
        self.last_input = self.clock.now()

    def advance(self, dt: float) -> None:
        if self.watchdog_hz and self.program_running and self.clock.now() - self.last_input > 1.0 / self.watchdog_hz:
            self.program_running, self.target = False, None  # rtde_set_watchdog(..., "stop")
        if self.target is None or not self.program_running or self.safety_mode not in (1, 2):
            self.qd[:] = 0.0
            return
        k = min(1.0, dt / self.lookahead)  # first-order tracking of the servo target
        R, R_t = rotvec_to_matrix(self.tcp[3:]), rotvec_to_matrix(self.target[3:])
        step = self.target[:3] - self.tcp[:3]
        self.tcp[:3] += k * step
        self.tcp[3:] = matrix_to_rotvec(rotvec_to_matrix(k * matrix_to_rotvec(R_t @ R.T)) @ R)
        self.qd[:] = float(np.linalg.norm(step)) * k / dt

    def protective_stop(self) -> None:
        self.safety_mode, self.program_running, self.target = 3, False, None
        self.protective_stop_at = self.clock.now()

    def drop_link(self, reachable: bool = False) -> None:
        self.link_up, self.reachable = False, reachable
        for part in self.parts:
            part._up = False
        self.program_running, self.target = False, None  # the RTDE program ends with the link


class _Part:
    def __init__(self, ctrl: FakeURController, kind: str):
        self.c, self.kind = ctrl, kind
        self._up = True
        ctrl.parts.append(self)

    def _call(self, name: str, *args: Any) -> None:
        self.c.log(f"{self.kind}.{name}", *args)
        if not (self._up and self.c.link_up):
            raise RuntimeError(f"RTDE {self.kind}: not connected")

    def isConnected(self) -> bool:
        return self._up and self.c.link_up

    def reconnect(self) -> bool:
        self.c.log(f"{self.kind}.reconnect")
        if not self.c.reachable:
            return False
        self.c.link_up = self._up = True
        if self.kind == "control":
            self.c.program_running = self.c.safety_mode in (1, 2)  # reconnect re-uploads the script
            self.c.watchdog_hz = 0.0
        return True

    def disconnect(self) -> None:
        self.c.log(f"{self.kind}.disconnect")
        self._up = False


class FakeRTDEReceive(_Part):
    def __init__(self, ctrl: FakeURController):
        super().__init__(ctrl, "receive")

    def getActualTCPPose(self) -> list[float]:
        self._call("getActualTCPPose")
        return self.c.tcp.tolist()

    def getActualQ(self) -> list[float]:
        self._call("getActualQ")
        return self.c.q.tolist()

    def getActualQd(self) -> list[float]:
        self._call("getActualQd")
        return self.c.qd.tolist()

    def getSafetyMode(self) -> int:
        self._call("getSafetyMode")
        return self.c.safety_mode

    def isProtectiveStopped(self) -> bool:
        self._call("isProtectiveStopped")
        return self.c.safety_mode == 3

    def getRobotMode(self) -> int:
        self._call("getRobotMode")
        return self.c.robot_mode


class FakeRTDEControl(_Part):
    def __init__(self, ctrl: FakeURController):
        super().__init__(ctrl, "control")

    def isProgramRunning(self) -> bool:
        self._call("isProgramRunning")
        return self.c.program_running

    def setTcp(self, pose: list[float]) -> bool:
        self._call("setTcp", list(pose))
        self.c.tcp_offset = list(pose)
        return True

    def setPayload(self, mass: float, cog: list[float]) -> bool:
        self._call("setPayload", mass, list(cog))
        self.c.payload = (mass, list(cog))
        return True

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._call("setWatchdog", min_frequency)
        self.c.watchdog_hz = min_frequency
        self.c.input_update()
        return True

    def kickWatchdog(self) -> bool:
        self._call("kickWatchdog")
        self.c.input_update()
        return True

    def initPeriod(self) -> datetime.timedelta:
        self._call("initPeriod")
        return datetime.timedelta(seconds=self.c.clock.now())

    def waitPeriod(self, t_cycle_start: datetime.timedelta) -> None:
        self._call("waitPeriod", t_cycle_start)
        self.c.clock.sleep_until(t_cycle_start.total_seconds() + 1.0 / self.c.frequency)

    def servoL(self, pose: list[float], speed: float, acceleration: float, time: float, lookahead_time: float,
               gain: float) -> bool:
        self._call("servoL", list(pose), speed, acceleration, time, lookahead_time, gain)
        if not self.c.program_running or self.c.safety_mode not in (1, 2):
            return False
        self.c.input_update()
        self.c.target, self.c.lookahead = np.array(pose, dtype=float), lookahead_time
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        self._call("servoStop", a)
        self.c.target = None
        return True

    def stopScript(self) -> None:
        self._call("stopScript")
        self.c.program_running, self.c.target = False, None

    def reuploadScript(self) -> bool:
        self._call("reuploadScript")
        if self.c.safety_mode not in (1, 2):
            return False
        self.c.program_running, self.c.watchdog_hz = True, 0.0
        self.c.input_update()
        return True


class FakeDashboard:
    def __init__(self, ctrl: FakeURController):
        self.c = ctrl

    def connect(self) -> None:
        self.c.log("dashboard.connect")

    def disconnect(self) -> None:
        self.c.log("dashboard.disconnect")

    def closeSafetyPopup(self) -> None:
        self.c.log("dashboard.closeSafetyPopup")

    def unlockProtectiveStop(self) -> None:
        self.c.log("dashboard.unlockProtectiveStop")
        if self.c.clock.now() - self.c.protective_stop_at < 5.0:
            raise RuntimeError("Cannot unlock protective stop until 5s after occurrence. Always inspect cause of "
                               "protective stop before unlocking")
        self.c.safety_mode = 1


class FakeRobotiqSocket:
    """The Robotiq URCap's ASCII socket: SET ... -> ack, GET VAR -> 'VAR n'."""

    def __init__(self) -> None:
        self.vars = {"ACT": 0, "GTO": 0, "STA": 0, "POS": 0, "PRE": 0, "OBJ": 3, "FLT": 0, "SPE": 0, "FOR": 0}
        self.object_at: int | None = None  # raw position where an object stops closing fingers
        self.moving_polls = 0  # GET OBJ answers 0 (moving) this many times after a move
        self._polls_left = 0
        self._final_obj = 3
        self.sent: list[str] = []
        self._reply = b""
        self.closed = False

    def sendall(self, data: bytes) -> None:
        line = data.decode("ascii").strip()
        self.sent.append(line)
        words = line.split()
        if words[0] == "GET":
            value = self.vars[words[1]]
            if words[1] == "OBJ" and self._polls_left > 0:
                self._polls_left -= 1
                value = 0 if self._polls_left else self._final_obj
            self._reply = f"{words[1]} {value}".encode()
            return
        pairs = dict(zip(words[1::2], (int(v) for v in words[2::2])))
        self.vars.update(pairs)
        if pairs.get("ACT") == 1:
            self.vars["STA"] = 3
        if pairs.get("GTO") == 1:
            pos = pairs.get("POS", self.vars["POS"])
            self.vars["PRE"] = pos
            if self.object_at is not None and pos > self.object_at:
                self.vars["POS"], self._final_obj = self.object_at, 2
            else:
                self.vars["POS"], self._final_obj = pos, 3
            self.vars["OBJ"], self._polls_left = self._final_obj, self.moving_polls
        self._reply = b"ack"

    def recv(self, n: int) -> bytes:
        reply, self._reply = self._reply, b""
        return reply

    def close(self) -> None:
        self.closed = True
