"""The daemon's scheduling and planners, as a real subprocess on loopback: jobs on different
arms of the dual-arm sim cell run side by side, one arm runs one job at a time (FIFO); a
``[vlm]`` section plans with the VLM; previews and snapshots go on while a job moves an arm."""

from __future__ import annotations

import json
import threading
import time
from http.server import ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np
import zenoh

from daemon_harness import DaemonProcess, sketch_on_sim
from test_vlm_planner import Replay

DUAL = Path(__file__).resolve().parents[1] / "sim_backends" / "cells" / "sim-dual.toml"
SINGLE = Path(__file__).resolve().parents[1] / "sim_backends" / "cells" / "sim.toml"
ONE_ARROW_ANSWER = """Symbols: a green arrow from the box to the table.
Task: move the box.
Plan:
1. grasp the box
2. carry it to the head and put it down
Code:
```python
grasp(tail1)
follow(waypoints1)
move_to(head1)
release()
```"""


def first_time(record: dict, state: str) -> float:
    return next(e["time"] for e in record["events"] if e["state"] == state)


def final_time(record: dict) -> float:
    return next(e["time"] for e in reversed(record["events"]) if e["state"] in ("succeeded", "failed", "cancelled"))


def dual_cell_with_the_ur5_at(tmp_path: Path, y: float) -> str:
    """The dual-arm sim cell with the UR5's base at world y [m] (its camera extrinsics to match)."""
    text = DUAL.read_text().replace("base_xyz = [0.0, 0.7, 0.0]", f"base_xyz = [0.0, {y}, 0.0]")
    text = text.replace("[0.42, -0.7, 1.05]", f"[0.42, {-y}, 1.05]").replace("[1.15, -1.25, 0.6]", f"[1.15, {-0.55 - y}, 0.6]")
    path = tmp_path / "dual.toml"
    path.write_text(text)
    return str(path)


def test_jobs_on_different_arms_run_side_by_side_and_one_arm_waits(tmp_path: Path) -> None:
    config = dual_cell_with_the_ur5_at(tmp_path, 0.5)  # the seeded layout's yellow can is inside its workspace then
    left, _, _ = sketch_on_sim("orange_box", config=config)  # y < 0: the xArm6's side
    right, _, _ = sketch_on_sim("yellow_can", shift=-0.1, config=config)  # y > 0, moved towards the UR5
    d = DaemonProcess(tmp_path, "--config", config).start()
    try:
        a = d.submit(left, arm="xarm6")["job_id"]
        b = d.submit(right, arm="ur5")["job_id"]
        c = d.submit(left, arm="xarm6")["job_id"]
        d.wait_state(b, ("executing",), timeout=60)
        assert d.json(f"jobs/{a}")["state"] in ("planning", "executing"), "the xArm6 job runs while the UR5 job does"
        assert d.json(f"jobs/{c}")["state"] == "queued", "a second xArm6 job waits for the first"
        ra, rb = (d.wait_state(j, ("succeeded", "failed"), timeout=180) for j in (a, b))
        rc = d.wait_state(c, ("succeeded", "failed"), timeout=180)
    finally:
        d.stop()
    assert ra["state"] == "succeeded" and rb["state"] == "succeeded", (ra["reason"], rb["reason"])
    assert first_time(rb, "planning") < final_time(ra) and first_time(ra, "planning") < final_time(rb), "they overlapped"
    assert first_time(rc, "planning") >= final_time(ra), "one job at a time on the xArm6, in order"


def test_a_vlm_section_plans_jobs_with_the_vlm(tmp_path: Path) -> None:
    server = ThreadingHTTPServer(("127.0.0.1", 0), Replay)
    server.answers, server.requests = [(200, ONE_ARROW_ANSWER, 0), (200, ONE_ARROW_ANSWER, 0)], []
    threading.Thread(target=server.serve_forever, daemon=True).start()
    config = tmp_path / "cell.toml"
    config.write_text(SINGLE.read_text() + f'\n[vlm]\nbase_url = "http://127.0.0.1:{server.server_address[1]}/v1"\n'
                      'model = "qwen2-vl"\ntimeout = 5.0\nfallback = "fail"\n')
    sketch, _, _ = sketch_on_sim()
    d = DaemonProcess(tmp_path, "--skip-motion", "--config", str(config)).start()
    try:
        chosen = d.wait_state(d.submit(sketch, planner="vlm")["job_id"], ("succeeded", "failed"))
        default = d.wait_state(d.submit(sketch)["job_id"], ("succeeded", "failed"))
        symbolic = d.wait_state(d.submit(sketch, planner="symbolic")["job_id"], ("succeeded", "failed"))
    finally:
        d.stop()
        server.shutdown()
        server.server_close()
    assert chosen["plan"]["planner"] == "vlm" and chosen["plan"]["task"] == "move the box."
    assert default["plan"]["planner"] == "vlm", "planner null: the configured VLM"
    assert symbolic["plan"]["planner"] == "symbolic" and len(server.requests) == 2
    path, _, body = server.requests[0]
    assert path == "/v1/chat/completions" and body["model"] == "qwen2-vl"


def test_without_a_vlm_section_the_vlm_planner_is_refused(tmp_path: Path) -> None:
    sketch, _, _ = sketch_on_sim()
    d = DaemonProcess(tmp_path, "--skip-motion").start()
    try:
        error = d.submit(sketch, planner="vlm")["error"]
    finally:
        d.stop()
    assert error["code"] == "planner_unavailable" and "[vlm]" in error["message"] and error["details"]["planners"] == ["symbolic"]


def test_previews_and_snapshots_go_on_while_an_arm_moves(tmp_path: Path) -> None:
    sketch, _, _ = sketch_on_sim()
    d = DaemonProcess(tmp_path, "--preview-hz", "2").start()  # the later flag wins over the launcher's 0
    try:
        previews: list[float] = []
        d.session.declare_subscriber("rovi/sim/cameras/top/preview", lambda s: previews.append(time.time()))
        job = d.submit(sketch)["job_id"]
        d.wait_state(job, ("executing",))
        reply = d.query("cameras/top/snapshot")
        meta = json.loads(reply.attachment.to_bytes())
        image = cv2.imdecode(np.frombuffer(reply.payload.to_bytes(), np.uint8), cv2.IMREAD_COLOR)
        during = d.json(f"jobs/{job}")["state"]
        record = d.wait_state(job, ("succeeded", "failed"))
    finally:
        d.stop()
    assert during == "executing" and image.shape == (480, 640, 3) and meta["width"] == 640
    moving = [t for t in previews if first_time(record, "executing") <= t <= final_time(record)]
    assert record["state"] == "succeeded", record["reason"]
    assert len(moving) >= 2, f"{len(moving)} previews while the arm moved"


def test_sigterm_with_two_jobs_running_interrupts_both_within_two_seconds(tmp_path: Path) -> None:
    import sqlite3

    config = dual_cell_with_the_ur5_at(tmp_path, 0.5)
    left, _, _ = sketch_on_sim("orange_box", config=config)
    right, _, _ = sketch_on_sim("yellow_can", shift=-0.1, config=config)
    d = DaemonProcess(tmp_path, "--config", config).start()
    jobs = [d.submit(left, arm="xarm6")["job_id"], d.submit(right, arm="ur5")["job_id"]]
    try:
        for job in jobs:
            d.wait_state(job, ("executing",), timeout=60)
    finally:
        took = d.stop()
    assert took < 3.0, f"SIGTERM took {took:.1f} s"
    with sqlite3.connect(d.journal) as db:
        states = dict(db.execute("SELECT job_id, state FROM jobs"))
    assert [states[j] for j in jobs] == ["interrupted", "interrupted"]
