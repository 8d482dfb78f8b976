"""Hand-eye calibration end to end on the sim cell, judged against its ground truth.

Both cameras are calibrated through `rovid calibrate` (in-process, the parser the CLI uses) with
image noise and +-0.5 mm / +-0.1 deg robot pose noise; the targets are the issue's: 2 mm and
0.2 deg. Fewer poses than the default 20 keep the suite quick; README has the 20-pose figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from calibration.board import DEFAULT_BOARD
from calibration.result import load_result
from drivers.config import load_cell_config
from drivers.errors import ConfigError
from drivers.poses import invert, make_pose, quat_to_matrix
from rovid.backends import build_cell, resolve_config
from rovid.calibrate_cli import add_calibrate_parser, run_calibrate
from sim_backends.calib_board import BOARD_LINK, board_pose_in_tcp

TARGET_MM, TARGET_DEG = 2.0, 0.2
JSON_KEYS = {"camera", "method", "poses_used", "reprojection_px", "residual_mm", "residual_deg",
             "translation_error_mm", "rotation_error_deg"}


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rovid")
    add_calibrate_parser(parser.add_subparsers(dest="command")).set_defaults(func=run_calibrate)
    return parser.parse_args(["calibrate", *argv])


def _run(capfd: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:
    rc = run_calibrate(_parse(*argv, "--json"))
    out = capfd.readouterr().out
    return rc, json.loads(out)


def test_both_command_forms_parse() -> None:
    args = _parse("--backend", "sim", "--camera", "top", "--poses", "8")
    assert (args.action, args.camera, args.poses, args.board) == ("run", "top", 8, DEFAULT_BOARD)
    args = _parse("verify", "--camera", "side", "--file", "x.json")
    assert (args.action, args.camera, args.file) == ("verify", "side", Path("x.json"))


def test_the_sim_board_rides_on_the_tcp_and_the_gripper_still_works() -> None:
    config = resolve_config("sim", None)
    config.sections["sim"].update(objects=0, distractors=0, drawer=False)
    spec = config.arms["xarm6"]
    config.arms["xarm6"] = dataclasses.replace(spec, params={**spec.params, "calibration_board": DEFAULT_BOARD})
    with build_cell(config) as cell:
        arm = cell.arms["xarm6"]
        arm.activate()
        assert arm.set_gripper(0.0, force=20.0) < 0.005
        assert arm.set_gripper(0.085) > 0.08
        client = arm.world.client
        links = {p.getJointInfo(arm.body, j, physicsClientId=client)[12].decode(): j
                 for j in range(p.getNumJoints(arm.body, physicsClientId=client))}
        state = p.getLinkState(arm.body, links[BOARD_LINK], computeForwardKinematics=True, physicsClientId=client)
        T_world_board = make_pose(quat_to_matrix(state[5]), state[4])
        T_tcp_board = invert(arm.true_tcp_in_world()) @ T_world_board
        np.testing.assert_allclose(T_tcp_board, board_pose_in_tcp(DEFAULT_BOARD), atol=1e-6)
        np.testing.assert_allclose(arm.read_state().tcp_pose, arm.true_tcp_in_world(), atol=1e-6)


def test_a_bad_board_spec_names_the_field() -> None:
    config = resolve_config("sim", None)
    spec = config.arms["xarm6"]
    config.arms["xarm6"] = dataclasses.replace(spec, params={**spec.params, "calibration_board": "8x8"})
    with pytest.raises(ConfigError, match=r"\[arms.xarm6\]: calibration_board: board spec '8x8'"):
        build_cell(config)


def test_calibrate_then_verify_the_top_camera(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "calib-top.json"
    rc, report = _run(capfd, "--backend", "sim", "--camera", "top", "--poses", "10", "--out", str(out))
    assert rc == 0 and set(report) == JSON_KEYS and report["camera"] == "top"
    assert report["poses_used"] >= 8
    assert report["translation_error_mm"] <= TARGET_MM and report["rotation_error_deg"] <= TARGET_DEG, report
    assert report["reprojection_px"] < 1.5 and report["residual_mm"] < 3.0

    doc = load_result(out)
    assert doc["camera"] == {"name": "top", "serial": "SIM-D435-TOP"} and doc["method"] == report["method"]
    assert len(doc["per_pose"]) == 10 and doc["intrinsics_check"]["warnings"] == []
    cell_toml = tmp_path / "cell.toml"
    shipped = Path(resolve_config("sim", None).source).read_text()
    cell_toml.write_text(shipped.split("# T_base_camera as a calibration")[0]
                         + f'[cameras.top.extrinsics.xarm6]\nfile = "{out.name}"\n')
    np.testing.assert_allclose(build_cell(load_cell_config(cell_toml)).T_base_camera("top", "xarm6"), doc["_T_base_camera"])

    rc, check = _run(capfd, "verify", "--backend", "sim", "--camera", "top", "--file", str(out), "--points", "3")
    assert rc == 0 and check["ok"] is True, check
    assert check["points_checked"] >= 2 and check["error_mm"] < 3.0
    assert check["notes"] and "jobs do not use this calibration" in check["notes"][0]  # the shipped cell has xyz/quat


def test_calibrate_the_side_camera(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    rc, report = _run(capfd, "--camera", "side", "--poses", "12", "--out", str(tmp_path / "side.json"))
    assert rc == 0 and report["poses_used"] >= 10
    assert report["translation_error_mm"] <= TARGET_MM and report["rotation_error_deg"] <= TARGET_DEG, report


def test_verify_refuses_another_cameras_file(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    from calibration.result import pose_dict, write_result

    out = write_result(tmp_path / "x.json", {"camera": {"name": "top", "serial": "SIM-D435-SIDE"}, "arm": {"name": "xarm6"},
                                            "T_base_camera": pose_dict(np.eye(4)), "T_tcp_board": pose_dict(np.eye(4))})
    rc, report = _run(capfd, "verify", "--camera", "top", "--file", str(out))
    assert rc == 2 and "is for camera serial 'SIM-D435-SIDE'" in report["error"]
