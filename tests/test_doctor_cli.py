"""``rovid doctor`` as a user runs it: a real subprocess, its JSON and its exit status."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def run_rovid(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rovid", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("arm, models", [(None, ["xarm6"]), ("ur5", ["ur5"]), ("dual", ["xarm6", "ur5"])])
def test_doctor_json_reports_the_sim_cell(arm: str | None, models: list[str]) -> None:
    args = ["doctor", "--backend", "sim", "--json"] + (["--arm", arm] if arm else [])
    proc = run_rovid(*args)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)  # stdout is pure JSON: no pybullet banner
    assert report["ok"] is True
    assert [a["model"] for a in report["arms"]] == models
    assert all(a["connected"] and a["fault"] is None and len(a["q"]) == 6 for a in report["arms"])
    assert [c["name"] for c in report["cameras"]] == ["top", "side"]
    for cam in report["cameras"]:
        assert {"serial", "width", "height", "fx", "fy", "cx", "cy", "depth_valid_ratio", "fps"} <= cam.keys()
        assert cam["depth_valid_ratio"] >= 0.9 and cam["fps"] > 0


def test_doctor_table_for_people() -> None:
    proc = run_rovid("doctor")
    assert proc.returncode == 0, proc.stderr
    assert "camera  top" in proc.stdout and "all devices healthy" in proc.stdout


def test_doctor_exits_nonzero_when_a_device_is_unreachable(tmp_path: Path) -> None:
    """A camera that cannot be constructed or reached fails the check with a readable error."""
    config = tmp_path / "cell.toml"
    config.write_text('name = "lab"\n[arms.a]\ntype = "sim"\nmodel = "xarm7"\n')
    proc = run_rovid("doctor", "--backend", "sim", "--config", str(config))
    assert proc.returncode == 2
    assert "model: 'xarm7' is not a sim arm model" in proc.stderr and "[arms.a]" in proc.stderr


def test_real_backend_without_config_says_what_to_do() -> None:
    proc = run_rovid("doctor", "--backend", "real")
    assert proc.returncode == 2
    assert "--backend real needs --config cell.toml" in proc.stderr
