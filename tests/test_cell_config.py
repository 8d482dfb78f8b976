"""drivers.config: cell.toml parsing and validation; every error names the file and the field."""

import re
from dataclasses import dataclass, field

import numpy as np
import pytest

from drivers.config import (
    CellConfig,
    DeviceSpec,
    build_device_config,
    load_cell_config,
    parse_cell_config,
)
from drivers.errors import ConfigError
from drivers.poses import quat_to_matrix

VALID = """\
name = "lab1"

[sim]
seed = 3
timestep = 0.002

[arms.left]
type = "xarm6"
ip = "192.168.1.201"
max_tcp_speed = 0.25

[arms.right]
type = "ur5"
ip = "192.168.1.202"

[cameras.overhead]
type = "realsense"
serial = "123456789012"

[cameras.overhead.extrinsics.left]
xyz = [0.6, 0.0, 0.75]
quat_xyzw = [0.0, 1.0, 0.0, 0.0]

[cameras.overhead.extrinsics.right]
xyz = [-0.6, 0.1, 0.75]
quat_xyzw = [0.0, 0.7071068, 0.0, 0.7071068]

[cameras.wrist]
type = "realsense"
serial = "987654321098"
"""


def write(tmp_path, text: str, name: str = "cell.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(tmp_path, text: str) -> tuple[str, str]:
    """Load ``text`` as a cell.toml and return (error message, path)."""
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_cell_config(path)
    return str(info.value), str(path)


# -- a valid cell ----------------------------------------------------------------------------


def test_valid_cell_two_arms_cameras_extrinsics_and_sim_section(tmp_path):
    path = write(tmp_path, VALID)
    cell = load_cell_config(path)

    assert isinstance(cell, CellConfig)
    assert cell.name == "lab1"
    assert cell.source == str(path)
    assert sorted(cell.arms) == ["left", "right"]
    assert cell.arms["left"] == DeviceSpec(
        "arm", "left", "xarm6", {"ip": "192.168.1.201", "max_tcp_speed": 0.25}
    )
    assert cell.arms["right"] == DeviceSpec("arm", "right", "ur5", {"ip": "192.168.1.202"})
    assert cell.arms["left"].where == "[arms.left]"

    assert sorted(cell.cameras) == ["overhead", "wrist"]
    # The extrinsics table is taken out of the camera's parameters.
    assert cell.cameras["overhead"] == DeviceSpec("camera", "overhead", "realsense", {"serial": "123456789012"})
    assert cell.cameras["wrist"].params == {"serial": "987654321098"}
    assert cell.cameras["wrist"].where == "[cameras.wrist]"

    assert sorted(cell.extrinsics) == [("overhead", "left"), ("overhead", "right")]
    T = cell.extrinsics[("overhead", "left")]
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[:3, 3], [0.6, 0.0, 0.75])
    # 180 degrees about y: the camera looks down (optical axis z -> base -z).
    np.testing.assert_allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    T_r = cell.extrinsics[("overhead", "right")]
    np.testing.assert_allclose(T_r[:3, 3], [-0.6, 0.1, 0.75])
    np.testing.assert_allclose(T_r[:3, :3], quat_to_matrix([0, 0.7071068, 0, 0.7071068]), atol=1e-12)

    assert cell.sections == {"sim": {"seed": 3, "timestep": 0.002}}


def test_cameras_only_cell_is_valid(tmp_path):
    cell = load_cell_config(write(tmp_path, 'name = "bench-2"\n[cameras.c1]\ntype = "sim"\n'))
    assert cell.arms == {}
    assert list(cell.cameras) == ["c1"]
    assert cell.extrinsics == {}
    assert cell.sections == {}


def test_parse_cell_config_from_dict_defaults_source():
    cell = parse_cell_config({"name": "sim", "arms": {"a": {"type": "sim"}}})
    assert cell.source == "<dict>"
    assert cell.arms["a"] == DeviceSpec("arm", "a", "sim", {})


def test_parse_cell_config_does_not_modify_input():
    data = {
        "name": "sim",
        "arms": {"a": {"type": "sim", "x": 1}},
        "cameras": {"c": {"type": "sim", "extrinsics": {"a": {"xyz": [0, 0, 1], "quat_xyzw": [0, 0, 0, 1]}}}},
    }
    parse_cell_config(data)
    assert data["arms"]["a"] == {"type": "sim", "x": 1}
    assert "extrinsics" in data["cameras"]["c"]
    assert data["name"] == "sim"


# -- file-level errors -----------------------------------------------------------------------


def test_file_not_found_names_the_path(tmp_path):
    path = tmp_path / "missing" / "cell.toml"
    with pytest.raises(ConfigError, match=re.escape(f"cell config {path} does not exist")) as info:
        load_cell_config(path)
    assert isinstance(info.value.__cause__, FileNotFoundError)


def test_invalid_toml_names_the_file(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[arms.left\ntype = "sim"\n')
    assert message.startswith(f"{path}: not valid TOML: ")
    assert "line 2" in message


# -- field errors ----------------------------------------------------------------------------


def test_missing_name(tmp_path):
    message, path = load_error(tmp_path, '[arms.a]\ntype = "sim"\n')
    assert message.startswith(f"{path}: ")
    assert "top-level 'name'" in message
    assert "missing" in message


@pytest.mark.parametrize("bad", ["Lab1", "1lab", "lab one", "lab/1", "a" * 33, ""])
def test_bad_cell_name_characters(tmp_path, bad):
    message, path = load_error(tmp_path, f'name = "{bad}"\n[arms.a]\ntype = "sim"\n')
    assert message.startswith(f"{path}: name: name {bad!r} must start with a lowercase letter")
    assert "a-z, 0-9, _ and -" in message


def test_bad_arm_name_characters(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[arms.Left]\ntype = "sim"\n')
    assert message.startswith(f"{path}: [arms.Left]: name 'Left' must start with a lowercase letter")


def test_bad_camera_name_characters(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[cameras."cam 1"]\ntype = "sim"\n')
    assert message.startswith(f"{path}: [cameras.cam 1]: name 'cam 1' must start")


def test_missing_arm_type(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[arms.left]\nip = "10.0.0.2"\n')
    assert message == f'{path}: [arms.left] needs type = "..." (e.g. "sim")'


def test_non_string_camera_type(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[cameras.top]\ntype = 3\n')
    assert message == f'{path}: [cameras.top] needs type = "..." (e.g. "sim")'


def test_arms_not_a_table(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\narms = ["left", "right"]\n')
    assert message == f"{path}: [arms] must be a table, got list"


def test_one_arm_not_a_table(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[arms]\nleft = "xarm6"\n')
    assert message == f"{path}: [arms.left] must be a table, got str"


def test_cell_without_devices(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\n[sim]\nseed = 0\n')
    assert message == f"{path}: the cell has no [arms.*] and no [cameras.*] table"


def test_extrinsics_naming_an_unknown_arm(tmp_path):
    text = VALID.replace("[cameras.overhead.extrinsics.right]", "[cameras.overhead.extrinsics.rigth]")
    message, path = load_error(tmp_path, text)
    assert message == (
        f"{path}: [cameras.overhead.extrinsics.rigth] names arm 'rigth', which is not in the cell "
        "(arms: ['left', 'right'])"
    )


def test_non_unit_quaternion(tmp_path):
    text = VALID.replace("quat_xyzw = [0.0, 1.0, 0.0, 0.0]", "quat_xyzw = [0.0, 2.0, 0.0, 0.0]")
    message, path = load_error(tmp_path, text)
    assert message == (
        f"{path}: [cameras.overhead.extrinsics.left].quat_xyzw has norm 2.0000, expected a unit quaternion"
    )


def test_slightly_non_unit_quaternion_is_accepted(tmp_path):
    # Hand-typed quaternions with 7 digits are normalised, not refused.
    text = VALID.replace("quat_xyzw = [0.0, 1.0, 0.0, 0.0]", "quat_xyzw = [0.0, 1.0004, 0.0, 0.0]")
    T = load_cell_config(write(tmp_path, text)).extrinsics[("overhead", "left")]
    np.testing.assert_allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]), atol=1e-12)


def test_wrong_length_xyz(tmp_path):
    text = VALID.replace("xyz = [0.6, 0.0, 0.75]", "xyz = [0.6, 0.0]")
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.overhead.extrinsics.left].xyz must be a list of 3 numbers, got [0.6, 0.0]"


def test_missing_quaternion(tmp_path):
    text = VALID.replace("quat_xyzw = [0.0, 1.0, 0.0, 0.0]\n", "")
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.overhead.extrinsics.left].quat_xyzw must be a list of 4 numbers, got None"


def test_non_numeric_xyz(tmp_path):
    text = VALID.replace("xyz = [0.6, 0.0, 0.75]", 'xyz = [0.6, "0", 0.75]')
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.overhead.extrinsics.left].xyz must be a list of 3 numbers, got [0.6, '0', 0.75]"


def test_boolean_is_not_a_number(tmp_path):
    text = VALID.replace("xyz = [0.6, 0.0, 0.75]", "xyz = [0.6, true, 0.75]")
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.overhead.extrinsics.left].xyz must be a list of 3 numbers, got [0.6, True, 0.75]"


def test_non_finite_xyz(tmp_path):
    text = VALID.replace("xyz = [0.6, 0.0, 0.75]", "xyz = [0.6, nan, 0.75]")
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.overhead.extrinsics.left].xyz must be finite, got [0.6, nan, 0.75]"


def test_unknown_pose_keys(tmp_path):
    text = VALID.replace("xyz = [0.6, 0.0, 0.75]", "xyz = [0.6, 0.0, 0.75]\nrpy = [0, 0, 0]\nframe = 'x'")
    message, path = load_error(tmp_path, text)
    assert message == (
        f"{path}: [cameras.overhead.extrinsics.left]: unknown keys ['frame', 'rpy'] (a pose has xyz and quat_xyzw)"
    )


def test_extrinsics_not_a_table(tmp_path):
    text = 'name = "lab1"\n[arms.a]\ntype = "sim"\n[cameras.c]\ntype = "sim"\nextrinsics = [1, 2]\n'
    message, path = load_error(tmp_path, text)
    assert message == f"{path}: [cameras.c.extrinsics] must be a table, got list"


def test_unknown_top_level_scalar_key(tmp_path):
    message, path = load_error(tmp_path, 'name = "lab1"\nseed = 4\n[arms.a]\ntype = "sim"\n')
    assert message == (
        f"{path}: unknown top-level key 'seed' (expected name, [arms.*], [cameras.*] or a backend section)"
    )


# -- build_device_config ---------------------------------------------------------------------


@dataclass(frozen=True)
class PointArmConfig:
    """A small backend config, validated like the real ones."""

    ip: str
    max_tcp_speed: float = 0.25  # m/s
    rates_hz: tuple = field(default=(100.0,))

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tcp_speed <= 1.0:
            raise ConfigError(f"max_tcp_speed must be in (0, 1] m/s, got {self.max_tcp_speed}")


def spec(**params) -> DeviceSpec:
    return DeviceSpec("arm", "x", "point", params)


def test_build_device_config_valid():
    cfg = build_device_config(PointArmConfig, spec(ip="10.0.0.2", max_tcp_speed=0.5))
    assert cfg == PointArmConfig(ip="10.0.0.2", max_tcp_speed=0.5)


def test_build_device_config_from_loaded_file(tmp_path):
    cell = load_cell_config(write(tmp_path, 'name = "lab1"\n[arms.x]\ntype = "point"\nip = "10.0.0.9"\n'))
    assert build_device_config(PointArmConfig, cell.arms["x"]) == PointArmConfig(ip="10.0.0.9")


def test_build_device_config_unknown_field_lists_accepted_fields():
    with pytest.raises(ConfigError) as info:
        build_device_config(PointArmConfig, spec(ip="10.0.0.2", max_speed=0.5), source="lab1.toml")
    assert str(info.value) == (
        "lab1.toml [arms.x]: unknown field(s) ['max_speed']; type 'point' accepts "
        "['ip', 'max_tcp_speed', 'rates_hz']"
    )


def test_build_device_config_missing_required_field():
    with pytest.raises(ConfigError) as info:
        build_device_config(PointArmConfig, spec(max_tcp_speed=0.5))
    message = str(info.value)
    assert message.startswith("cell.toml [arms.x]: ")
    assert "missing 1 required" in message
    assert "'ip'" in message
    assert isinstance(info.value.__cause__, TypeError)


def test_build_device_config_post_init_error_gets_table_prefix():
    with pytest.raises(ConfigError) as info:
        build_device_config(PointArmConfig, spec(ip="10.0.0.2", max_tcp_speed=3.0), source="lab1.toml")
    assert str(info.value) == "lab1.toml [arms.x]: max_tcp_speed must be in (0, 1] m/s, got 3.0"
    assert isinstance(info.value.__cause__, ConfigError)
