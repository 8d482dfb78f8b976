"""``run_doctor`` on cells with a faulted arm and an unreachable camera."""

from __future__ import annotations

from drivers import BackendRegistry, Camera, Cell, ConnectionLost, Frame, Intrinsics
from drivers.config import DeviceSpec
from rovid.backends import ARM_TYPES, build_cell, resolve_config
from rovid.doctor import run_doctor


class UnpluggedCamera(Camera):
    """A camera whose USB cable is out: connect fails like a real driver's would."""

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: object) -> "UnpluggedCamera":
        return cls(spec.name, serial="000000000000")

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)

    def _connect(self) -> None:
        raise ConnectionLost(f"camera {self.name}: no device with serial {self.serial}; check the USB 3 cable")

    def _read(self, timeout: float) -> Frame:
        raise AssertionError("never reached")

    def _close(self) -> None:
        pass


def test_faulted_arm_makes_the_report_not_ok() -> None:
    cell = build_cell(resolve_config("sim", None))
    arm = cell.arms["xarm6"]
    arm.connect()
    arm.emergency_stop()
    report = run_doctor(cell)
    assert report["ok"] is False
    assert report["arms"][0]["fault"] == {"code": 1, "message": "emergency stop (sim)"}


def test_unreachable_camera_is_reported_with_its_error() -> None:
    cameras = BackendRegistry[Camera]("camera")
    cameras.register("unplugged", f"{__name__}:UnpluggedCamera")
    cameras.register("sim", "sim_backends.sim_camera:SimCamera")
    config = resolve_config("sim", None)
    config.cameras["top"] = DeviceSpec("camera", "top", "unplugged", {})
    report = run_doctor(Cell.build(config, ARM_TYPES, cameras))
    top = next(c for c in report["cameras"] if c["name"] == "top")
    assert report["ok"] is False and top["connected"] is False
    assert "check the USB 3 cable" in top["error"]
    assert next(c for c in report["cameras"] if c["name"] == "side")["connected"] is True

