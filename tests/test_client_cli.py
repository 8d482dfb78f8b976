"""The reference client CLI (``rovid submit / jobs / cancel / estop / snapshot``) as a newcomer
runs it: subprocesses against the daemon, a real subprocess too, over Zenoh on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from daemon_harness import DaemonProcess, sketch_on_sim


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory):
    d = DaemonProcess(tmp_path_factory.mktemp("cli"), "--skip-motion").start()
    yield d
    d.stop()


def rovid(d: DaemonProcess, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rovid", *args, "--connect", d.endpoint], capture_output=True, text=True,
                          timeout=timeout)


def test_snapshot_then_submit_wait_then_jobs(daemon: DaemonProcess, tmp_path: Path) -> None:
    frame = tmp_path / "frame.png"
    shot = rovid(daemon, "snapshot", "--camera", "top", "-o", str(frame))
    assert shot.returncode == 0, shot.stderr
    assert "saved" in shot.stdout and cv2.imread(str(frame)).shape == (480, 640, 3)
    sketch = tmp_path / "sketch.png"
    sketch.write_bytes(sketch_on_sim()[0])
    done = rovid(daemon, "submit", str(sketch), "--camera", "top", "--wait")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "succeeded" in done.stdout and "[" in done.stdout, "a progress bar, then the outcome"
    listed = rovid(daemon, "jobs", "--json")
    jobs = json.loads(listed.stdout)["jobs"]
    assert listed.returncode == 0 and jobs[0]["state"] == "succeeded"


def test_rejections_and_cancel_of_an_unknown_job_exit_non_zero_with_the_reason(daemon: DaemonProcess, tmp_path: Path) -> None:
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 128, np.uint8))
    rejected = rovid(daemon, "submit", str(blank), "--camera", "top")
    assert rejected.returncode == 1 and "rejected (unparsable_sketch)" in rejected.stdout
    wrong = rovid(daemon, "submit", str(tmp_path / "notes.txt"), "--camera", "top")
    assert wrong.returncode == 2 and "is not .png, .jpg or .json" in wrong.stderr
    cancel = rovid(daemon, "cancel", "nope")
    assert cancel.returncode == 1 and "unknown_job" in cancel.stdout


def test_estop_and_release(daemon: DaemonProcess) -> None:
    pressed = rovid(daemon, "estop")
    assert pressed.returncode == 0 and "ENGAGED" in pressed.stdout
    released = rovid(daemon, "estop", "--release")
    assert released.returncode == 0 and "released" in released.stdout


def test_no_daemon_is_a_clear_error() -> None:
    from rovid.daemon_process import free_port

    out = subprocess.run([sys.executable, "-m", "rovid", "jobs", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no rovid daemon answered rovi/sim/jobs" in out.stderr
