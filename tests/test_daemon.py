"""The daemon as a real subprocess on the sim backend, with real Zenoh sessions on loopback."""

from __future__ import annotations

import json
import signal
import sqlite3
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh

from daemon_harness import DaemonProcess, sketch_on_sim


@pytest.fixture(scope="module")
def sketch() -> bytes:
    return sketch_on_sim()[0]


@pytest.fixture(scope="module")
def dry(tmp_path_factory: pytest.TempPathFactory):
    d = DaemonProcess(tmp_path_factory.mktemp("dry"), "--skip-motion").start()
    yield d
    d.stop()


def test_submit_events_succeeded_with_real_motion(tmp_path: Path, sketch: bytes) -> None:
    d = DaemonProcess(tmp_path).start()
    try:
        events: list[dict] = []
        sub = d.session.declare_subscriber("rovi/sim/jobs/*/events", lambda s: events.append(json.loads(s.payload.to_bytes())))
        states: list[dict] = []
        arm_sub = d.session.declare_subscriber("rovi/sim/arms/xarm6/state", lambda s: states.append(json.loads(s.payload.to_bytes())))
        reply = d.submit(sketch, request_id="r-1")
        assert reply["state"] == "queued" and len(reply["job_id"]) == 16
        assert d.submit(sketch, request_id="r-1")["job_id"] == reply["job_id"], "a retried request_id is the same job"
        record = d.wait_state(reply["job_id"], ("succeeded", "failed"))
        assert record["state"] == "succeeded", (record.get("reason"), record.get("error"), d.log_tail())
        time.sleep(0.5)
        mine = [e["state"] for e in events if e["job_id"] == reply["job_id"]]
        assert mine[0] == "queued" and mine[1] == "planning" and "executing" in mine and mine[-1] == "succeeded"
        assert {"job_id", "state", "step", "steps", "progress", "reason", "time"} <= set(events[-1])
        assert record["plan"]["code"].startswith("grasp(tail1)")
        assert len(states) > 20 and {"q", "tcp", "fault_code"} <= set(states[-1])
        sub.undeclare()
        arm_sub.undeclare()
    finally:
        took = d.stop()
    assert took < 3.0, "SIGTERM: stopped within 2 s (plus process exit)"


@pytest.mark.parametrize("payload, encoding, attachment, code", [
    (b"not an image", zenoh.Encoding.IMAGE_PNG, {"camera": "top"}, "undecodable_image"),
    (b"", zenoh.Encoding.IMAGE_PNG, {"camera": "top"}, "empty_payload"),
    (None, zenoh.Encoding.TEXT_PLAIN, {"camera": "top"}, "bad_encoding"),
    (None, zenoh.Encoding.IMAGE_PNG, {"camera": "back"}, "unknown_camera"),
    (None, zenoh.Encoding.IMAGE_PNG, b"{not json", "bad_attachment"),
    (None, zenoh.Encoding.IMAGE_PNG, {"camera": "top", "color": "red"}, "bad_attachment"),
    (None, zenoh.Encoding.IMAGE_PNG, None, "missing_attachment"),
    (b'{"width": 320, "height": 240, "strokes": []}', zenoh.Encoding.APPLICATION_JSON, {"camera": "top"}, "image_size_mismatch"),
    (b'[1, 2', zenoh.Encoding.APPLICATION_JSON, {"camera": "top"}, "bad_vector_sketch"),
    ("small", zenoh.Encoding.IMAGE_PNG, {"camera": "top"}, "image_size_mismatch"),
    ("blank", zenoh.Encoding.IMAGE_PNG, {"camera": "top"}, "unparsable_sketch"),
])
def test_bad_payloads_get_error_replies(dry: DaemonProcess, sketch: bytes, payload, encoding, attachment, code: str) -> None:
    if payload is None:
        payload = sketch
    elif payload == "small":
        payload = cv2.imencode(".png", np.zeros((240, 320, 3), np.uint8))[1].tobytes()
    elif payload == "blank":
        payload = cv2.imencode(".png", np.full((480, 640, 3), 128, np.uint8))[1].tobytes()
    reply = dry.json("jobs/submit", payload=payload, encoding=encoding, attachment=attachment)
    assert reply["error"]["code"] == code, reply
    assert reply["error"]["message"]
    assert dry.proc.poll() is None, "the daemon survives"


def test_two_clients_at_once_are_both_queued_fifo(dry: DaemonProcess, sketch: bytes) -> None:
    other = zenoh.open(__import__("rovid.zenoh_config", fromlist=["x"]).zenoh_config(connect=[dry.endpoint]))
    replies: dict[str, dict] = {}

    def send(name: str, session: zenoh.Session) -> None:
        for r in session.get("rovi/sim/jobs/submit", payload=sketch, encoding=zenoh.Encoding.IMAGE_PNG,
                             attachment=json.dumps({"camera": "top", "client": name}), timeout=15.0):
            replies[name] = json.loads(r.ok.payload.to_bytes())

    threads = [threading.Thread(target=send, args=("a", dry.session)), threading.Thread(target=send, args=("b", other))]
    [t.start() for t in threads]
    [t.join() for t in threads]
    other.close()
    assert all(r["state"] == "queued" for r in replies.values()), replies
    records = [dry.wait_state(r["job_id"], ("succeeded",)) for r in replies.values()]
    order = sorted(records, key=lambda r: r["created"])
    starts = [next(e["time"] for e in r["events"] if e["state"] == "planning") for r in order]
    assert starts[0] <= starts[1], "the first queued runs first"
    listed = dry.json("jobs")["jobs"]
    assert {r["job_id"] for r in records} <= {j["job_id"] for j in listed}


def test_rate_limit_and_cancel_queued(dry: DaemonProcess, sketch: bytes) -> None:
    from concurrent.futures import ThreadPoolExecutor

    codes: list[str] = []
    with ThreadPoolExecutor(8) as pool:  # 8 at a time, past the burst of 20 and the refill of 5/s on a machine of any speed
        while "rate_limited" not in codes and len(codes) < 400:
            codes += pool.map(lambda _: dry.submit(sketch, client="spammer").get("error", {}).get("code", "queued"), range(40))
    assert "rate_limited" in codes and "queued" in codes
    unknown = dry.json("jobs/nope/cancel")
    assert unknown["error"]["code"] == "unknown_job"


def test_estop_mid_job_stops_the_arm_and_refuses_jobs(tmp_path: Path, sketch: bytes) -> None:
    d = DaemonProcess(tmp_path).start()
    try:
        states: list[tuple[float, dict]] = []  # (arrival [s, monotonic], state)
        d.session.declare_subscriber("rovi/sim/arms/xarm6/state",
                                     lambda s: states.append((time.monotonic(), json.loads(s.payload.to_bytes()))))
        job = d.submit(sketch)
        d.wait_state(job["job_id"], ("executing",))
        time.sleep(1.5)  # moving now
        before = [np.array(s["tcp"]["xyz"]) for _, s in states[-6:]]
        assert max(np.linalg.norm(p - before[0]) for p in before) > 0.005, "the arm was moving when the e-stop came"
        assert d.json("estop") == {"estop": True}
        answered = time.monotonic()
        time.sleep(0.6)
        period = 0.05  # 20 Hz: the control loop's and the state publication's
        settled = [s for t, s in states if t > answered + 2 * period]  # one period to stop, one to publish it
        assert len(settled) >= 5 and all(s["fault_code"] != 0 for s in settled), "the arm reports the e-stop"
        xyz = [np.array(s["tcp"]["xyz"]) for s in settled]
        assert max(np.linalg.norm(p - xyz[0]) for p in xyz) < 0.001, "the arm stood still one period after the e-stop"
        record = d.wait_state(job["job_id"], ("failed",), timeout=10)
        assert "e-stop" in record["reason"]
        assert d.submit(sketch)["error"]["code"] == "estop_engaged"
        assert d.json("estop/release") == {"estop": False}
        assert "job_id" in d.submit(sketch)
    finally:
        d.stop()


def test_sigkill_mid_job_then_restart_marks_it_interrupted(tmp_path: Path, sketch: bytes) -> None:
    d = DaemonProcess(tmp_path).start()
    job = d.submit(sketch)
    queued = d.submit(sketch)
    d.wait_state(job["job_id"], ("executing",))
    d.stop(signal.SIGKILL)
    with sqlite3.connect(d.journal) as db:  # the journal file is intact after the kill
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    again = DaemonProcess(tmp_path, "--skip-motion", journal=d.journal).start()
    try:
        record = again.json(f"jobs/{job['job_id']}")
        assert record["state"] == "interrupted" and "resubmit" in record["reason"]
        assert [e["state"] for e in record["events"]][-1] == "interrupted"
        assert again.wait_state(queued["job_id"], ("succeeded",))["state"] == "succeeded", "queued jobs survive and run"
    finally:
        again.stop()
