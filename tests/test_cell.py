"""drivers.cell: building a cell through registries, extrinsics lookup, connect/close."""

import numpy as np
import pytest

from drivers.cell import Cell, CellContext
from drivers.clock import WallClock
from drivers.config import parse_cell_config
from drivers.errors import ConfigError, ConnectionLost
from drivers.registry import BackendRegistry
import fakes_cell  # pytest puts tests/ on sys.path

MODULE = fakes_cell.__name__
CAMERA_POSE = {"xyz": [0.6, 0.0, 0.75], "quat_xyzw": [0.0, 1.0, 0.0, 0.0]}


def registries():
    arms = BackendRegistry("arm")
    arms.register("fake", f"{MODULE}:FakeArm")
    arms.register("world", f"{MODULE}:WorldArm")
    cameras = BackendRegistry("camera")
    cameras.register("fake", f"{MODULE}:FakeCamera")
    cameras.register("other-clock", f"{MODULE}:OtherClockCamera")
    return arms, cameras


def config(arms=None, cameras=None, **sections):
    data = {
        "name": "lab1",
        "arms": arms if arms is not None else {"left": {"type": "fake"}, "right": {"type": "fake"}},
        "cameras": cameras
        if cameras is not None
        else {"top": {"type": "fake", "serial": "123", "extrinsics": {"left": CAMERA_POSE}}},
        **sections,
    }
    return parse_cell_config(data, source="/etc/rovid/lab1.toml")


def build(cfg=None) -> Cell:
    return Cell.build(cfg or config(), *registries())


def events(cell: Cell) -> list:
    return cell.context.lookup("events")


# -- build -----------------------------------------------------------------------------------


def test_build_constructs_every_device_without_io():
    cell = build()
    assert cell.name == "lab1"
    assert sorted(cell.arms) == ["left", "right"]
    assert list(cell.cameras) == ["top"]
    assert all(type(a) is fakes_cell.FakeArm for a in cell.arms.values())
    assert cell.arms["left"].name == "left"
    assert type(cell.cameras["top"]) is fakes_cell.FakeCamera
    assert cell.cameras["top"].serial == "123"
    assert not any(d.is_connected for d in [*cell.arms.values(), *cell.cameras.values()])
    assert events(cell) == []
    # Without a clock owner the cell runs on the wall clock.
    assert isinstance(cell.clock, WallClock)


def test_build_with_an_unregistered_type_lists_known_types():
    with pytest.raises(ConfigError, match=r"unknown arm type 'xarm6'; known types: \['fake', 'world'\]"):
        build(config(arms={"left": {"type": "xarm6"}}, cameras={}))


def test_devices_share_cell_resources_and_the_clock_owner():
    cfg = config(arms={"left": {"type": "world"}, "right": {"type": "world"}}, sim={"seed": 42})
    before = fakes_cell.FakeWorld.instances
    cell = build(cfg)
    assert fakes_cell.FakeWorld.instances == before + 1  # made once for the whole cell
    world = cell.arms["left"].world
    assert cell.arms["right"].world is world
    assert world.seed == 42  # from the [sim] section
    assert cell.cameras["top"].world is world  # cameras built after arms can look it up
    assert cell.clock is fakes_cell.WORLD_CLOCK


# -- extrinsics ------------------------------------------------------------------------------


def test_T_base_camera_lookup():
    cell = build()
    T = cell.T_base_camera("top", "left")
    np.testing.assert_allclose(T[:3, 3], [0.6, 0.0, 0.75])
    np.testing.assert_allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    # A copy: changing it does not change the cell's calibration.
    T[0, 3] = 99.0
    assert cell.T_base_camera("top", "left")[0, 3] == pytest.approx(0.6)


def test_missing_extrinsics_tells_how_to_calibrate():
    cell = build()
    with pytest.raises(ConfigError) as info:
        cell.T_base_camera("top", "right")
    assert str(info.value) == (
        "cell lab1: no extrinsics for camera 'top' in arm 'right' base frame; "
        "run `rovid calibrate --camera top --arm right` or add "
        "[cameras.top.extrinsics.right] to /etc/rovid/lab1.toml"
    )
    assert info.value.__cause__ is None
    assert info.value.__suppress_context__


# -- connect / close -------------------------------------------------------------------------


def test_connect_opens_everything_and_close_closes_arms_first():
    cell = build()
    cell.connect()
    assert events(cell) == ["left.connect", "right.connect", "top.connect"]
    assert all(d.is_connected for d in [*cell.arms.values(), *cell.cameras.values()])
    cell.close()
    assert events(cell)[3:] == ["left.close", "right.close", "top.close"]


def test_connect_closes_opened_devices_when_a_later_one_fails():
    cfg = config(
        cameras={
            "top": {"type": "fake", "fail_connect": True},
            "side": {"type": "fake"},
        }
    )
    cell = build(cfg)
    with pytest.raises(ConnectionLost, match="camera top: not found"):
        cell.connect()
    assert events(cell) == ["left.connect", "right.connect", "top.connect", "left.close", "right.close"]
    assert not any(d.is_connected for d in [*cell.arms.values(), *cell.cameras.values()])


def test_connect_failure_of_the_first_device_closes_nothing_else():
    cfg = config(arms={"left": {"type": "fake", "fail_connect": True}, "right": {"type": "fake"}})
    cell = build(cfg)
    with pytest.raises(ConnectionLost, match="arm left: no answer"):
        cell.connect()
    assert events(cell) == ["left.connect"]


def test_cell_context_manager_and_close_stops_active_arms():
    cell = build()
    with cell as entered:
        assert entered is cell
        cell.arms["left"].activate()
    assert events(cell)[3:] == [
        "left.activate", "left.stop", "left.deactivate", "left.close", "right.close", "top.close"
    ]


def test_close_keeps_closing_after_a_failure_and_reraises_it(caplog):
    cell = build()
    cell.connect()

    def broken_close():
        raise ConnectionLost("arm left: link dropped")

    cell.arms["left"]._close = broken_close
    with pytest.raises(ConnectionLost, match="arm left: link dropped"):
        cell.close()
    assert events(cell)[3:] == ["right.close", "top.close"]
    assert "closing left failed: arm left: link dropped" in caplog.text


# -- CellContext -----------------------------------------------------------------------------


def test_cell_context_shared_makes_once():
    context = CellContext(config())
    made = []

    def make():
        made.append(1)
        return {"bodies": []}

    first = context.shared("world", make)
    second = context.shared("world", make)
    assert first is second
    assert made == [1]
    assert context.lookup("world") is first
    assert context.lookup("absent") is None


def test_cell_context_section_is_a_copy():
    context = CellContext(config(sim={"seed": 1}))
    section = context.section("sim")
    assert section == {"seed": 1}
    section["seed"] = 2
    assert context.section("sim") == {"seed": 1}
    assert context.section("realsense") == {}


def test_provide_clock_conflict_raises_config_error():
    context = CellContext(config())
    sim_clock = WallClock()
    context.provide_clock(sim_clock, owner="sim")
    context.provide_clock(sim_clock, owner="sim")  # the same owner again is fine
    assert context.clock is sim_clock
    with pytest.raises(ConfigError) as info:
        context.provide_clock(WallClock(), owner="replay")
    assert str(info.value) == "cell lab1: backends sim and replay both need to own the clock"
    assert context.clock is sim_clock


def test_two_clock_owners_in_one_cell_fail_at_build():
    cfg = config(arms={"left": {"type": "world"}}, cameras={"top": {"type": "other-clock"}})
    with pytest.raises(ConfigError, match="backends world and replay both need to own the clock"):
        build(cfg)
