"""The result file and the cell loading it: `file = ...` extrinsics, serial checks, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calibration.result import FORMAT, VERSION, ResultFileError, load_result, pose_dict, write_result
from drivers import config as cell_config
from drivers.cell import Cell
from drivers.config import load_cell_config
from drivers.errors import ConfigError
from drivers.poses import look_at, make_pose, rotvec_to_matrix

T_TRUE = look_at([1.15, -0.55, 0.6], [0.4, 0.0, 0.05])


def _result(path: Path, serial: str = "SN-TOP", arm: str = "left", **extra: object) -> Path:
    doc = {"camera": {"name": "top", "serial": serial}, "arm": {"name": arm, "model": "xarm6"},
           "T_base_camera": pose_dict(T_TRUE), "T_tcp_board": pose_dict(make_pose(rotvec_to_matrix([0.1, 0, 0]), [0, 0, 0.1])),
           **extra}
    return write_result(path, doc)


def _cell_toml(folder: Path, extrinsics: str, serial: str | None = "SN-TOP") -> Path:
    path = folder / "cell.toml"
    path.write_text(f"""
name = "lab1"
[arms.left]
type = "fake"
[cameras.top]
type = "fake"
{f'serial = "{serial}"' if serial else ''}
[cameras.top.extrinsics.left]
{extrinsics}
""")
    return path


def _lookup(path: Path) -> np.ndarray:
    config = load_cell_config(path)
    return Cell(config, {}, {}, None).T_base_camera("top", "left")  # type: ignore[arg-type]


def test_the_format_constants_agree_between_writer_and_loader() -> None:
    assert (cell_config.CALIBRATION_FORMAT, cell_config.CALIBRATION_VERSION) == (FORMAT, VERSION)


def test_result_file_round_trips(tmp_path: Path) -> None:
    path = _result(tmp_path / "calib.json", method="park+ba")
    doc = load_result(path)
    assert doc["format"] == FORMAT and doc["version"] == VERSION and doc["method"] == "park+ba"
    np.testing.assert_allclose(doc["_T_base_camera"], T_TRUE, atol=1e-12)
    assert not (tmp_path / "calib.json.tmp").exists()


def test_result_file_errors_say_what_to_do(tmp_path: Path) -> None:
    with pytest.raises(ResultFileError, match="does not exist; run `rovid calibrate`"):
        load_result(tmp_path / "none.json")
    (tmp_path / "old.json").write_text(json.dumps({"format": FORMAT, "version": 0}))
    with pytest.raises(ResultFileError, match="version 0.*run `rovid calibrate` again"):
        load_result(tmp_path / "old.json")


def test_cell_loads_t_base_camera_from_a_relative_file(tmp_path: Path) -> None:
    _result(tmp_path / "calib" / "top.json")
    np.testing.assert_allclose(_lookup(_cell_toml(tmp_path, 'file = "calib/top.json"')), T_TRUE, atol=1e-12)


def test_a_camera_without_a_serial_param_accepts_the_file(tmp_path: Path) -> None:
    _result(tmp_path / "top.json")
    np.testing.assert_allclose(_lookup(_cell_toml(tmp_path, 'file = "top.json"', serial=None)), T_TRUE, atol=1e-12)


@pytest.mark.parametrize("make, message", [
    (lambda d: None, r"camera top is not calibrated: .*top.json does not exist; run `rovid calibrate --camera top --arm left"),
    (lambda d: _result(d / "top.json", serial="SN-OTHER"),
     r"calibrates camera serial 'SN-OTHER', but camera top has serial 'SN-TOP' \(a swapped camera\?\); run `rovid calibrate"),
    (lambda d: _result(d / "top.json", arm="right"), r"base frame of arm 'right', not 'left'"),
    (lambda d: (d / "top.json").write_text("{nope"), r"cannot read .*top.json"),
    (lambda d: (d / "top.json").write_text(json.dumps({"format": FORMAT, "version": 2})), r"is not a rovid-hand-eye-calibration version 1"),
])
def test_unusable_calibration_files_refuse_jobs_on_that_camera_only(tmp_path: Path, make, message: str) -> None:
    make(tmp_path)
    path = _cell_toml(tmp_path, 'file = "top.json"')
    config = load_cell_config(path)  # the cell still loads: `rovid calibrate` must be able to open it
    assert ("top", "left") not in config.extrinsics
    with pytest.raises(ConfigError, match=message):
        Cell(config, {}, {}, None).T_base_camera("top", "left")  # type: ignore[arg-type]


def test_a_malformed_file_entry_is_a_config_error_at_load(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\[cameras.top.extrinsics.left\]: give either file"):
        load_cell_config(_cell_toml(tmp_path, 'file = "top.json"\nxyz = [0, 0, 1]'))
    with pytest.raises(ConfigError, match="give either file"):
        load_cell_config(_cell_toml(tmp_path, "file = 3"))
