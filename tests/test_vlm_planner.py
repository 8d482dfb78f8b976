"""The vlm planner against a local HTTP server that replays recorded answers."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Iterator

import numpy as np
import pytest

from rovid.instruction import Arrow, Circle, Instruction, Step
from rovid.planner import PlanError
from rovid.vlm import VlmConfig, VlmPlanner

INSTRUCTION = Instruction(640, 480, (
    Step(1, "green", (Arrow((100.0, 100.0), ((120.0, 110.0),), (160.0, 130.0)),)),
    Step(2, "blue", (Circle((300.0, 200.0), 30.0),)),
))
IMAGE = np.zeros((480, 640, 3), np.uint8)

NATIVE = """Symbols: a green arrow from the red cube to the free table; a blue circle on the can.
Task: move the red cube to the right, then pick up the can.
Plan:
1. grasp the red cube
2. carry it along the arrow and put it down
3. pick up the can
Code:
```python
grasp(tail1)
follow(waypoints1)
move_to(head1)
release()
grasp(center2)
lift(0.1)
```"""
ROVI_BOOK = """The green arrow starts at the cube and ends on the table.
Task: Move the cube.
Plan:
1. Grasp the cube at the starting point.
2. Move it to the ending point.
```python
grasp(starting_point1)
move(starting_point1, waypoint1, ending_point1)
Release_gripper()
```"""
HOSTILE = "Task: clean up\nPlan:\n1. tidy\n```python\nimport os\nos.system('rm -rf /')\n```"
UNKNOWN_KEYPOINT = "Task: move\nPlan:\n1. go\n```python\ngrasp(tail7)\n```"
NO_CODE = "Task: move the cube\nPlan:\n1. move it"


class Replay(BaseHTTPRequestHandler):
    """Answers POST /v1/chat/completions from the server's queue of (status, body, delay)."""

    def do_POST(self) -> None:  # noqa: N802 - http.server API
        length = int(self.headers["Content-Length"])
        self.server.requests.append((self.path, dict(self.headers), json.loads(self.rfile.read(length))))
        status, body, delay = self.server.answers.pop(0) if self.server.answers else (500, "empty queue", 0)
        time.sleep(delay)
        payload = json.dumps({"choices": [{"message": {"role": "assistant", "content": body}}]}) if status == 200 else body
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.end_headers()
            self.wfile.write(payload.encode())
        except BrokenPipeError:
            pass

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def server() -> Iterator[ThreadingHTTPServer]:
    srv = ThreadingHTTPServer(("127.0.0.1", 0), Replay)
    srv.answers, srv.requests = [], []
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def planner(srv: ThreadingHTTPServer, **kw: object) -> VlmPlanner:
    url = f"http://127.0.0.1:{srv.server_address[1]}/v1"
    return VlmPlanner(VlmConfig(url, "qwen2-vl", timeout=kw.pop("timeout", 2.0), backoff=0.01, **kw))  # type: ignore[arg-type]


def test_native_answer_becomes_a_validated_plan(server, monkeypatch) -> None:
    monkeypatch.setenv("ROVID_VLM_API_KEY", "sk-test")
    server.answers.append((200, NATIVE, 0))
    plan = planner(server).plan(IMAGE, IMAGE, INSTRUCTION)
    assert plan.planner == "vlm" and plan.task.startswith("move the red cube")
    assert [c.skill for c in plan.calls] == ["grasp", "follow", "move_to", "release", "grasp", "lift"]
    assert plan.steps[0] == "grasp the red cube" and len(plan.steps) == 3
    path, headers, body = server.requests[0]
    assert path == "/v1/chat/completions" and headers["Authorization"] == "Bearer sk-test"
    assert body["model"] == "qwen2-vl"
    parts = body["messages"][1]["content"]
    assert [p["type"] for p in parts].count("image_url") == 2
    assert parts[1]["image_url"]["url"].startswith("data:image/png;base64,")
    assert "tail1 at (100, 100)" in parts[-1]["text"] and "center2 at (300, 200)" in parts[-1]["text"]


def test_rovi_book_answer_plugs_in_unchanged(server) -> None:
    server.answers.append((200, ROVI_BOOK, 0))
    plan = planner(server).plan(IMAGE, IMAGE, INSTRUCTION)
    assert [str(c) for c in plan.calls] == ["grasp(starting_point1)", "follow(waypoint1)", "move_to(ending_point1)", "release()"]


@pytest.mark.parametrize("answer, why", [
    (HOSTILE, r"line 1: `import os`: only skill calls are allowed"),
    (UNKNOWN_KEYPOINT, r"'tail7' is not a keypoint of this sketch"),
    (NO_CODE, r"no code block"),
])
def test_bad_answers_fail_with_a_reason_or_fall_back(server, answer: str, why: str) -> None:
    server.answers.append((200, answer, 0))
    with pytest.raises(PlanError, match=why):
        planner(server, fallback="fail").plan(IMAGE, IMAGE, INSTRUCTION)
    server.answers.append((200, answer, 0))
    plan = planner(server).plan(IMAGE, IMAGE, INSTRUCTION)
    assert plan.planner == "symbolic (vlm fallback)" and plan.notes and "vlm failed" in plan.notes[0]
    assert [c.skill for c in plan.calls][:2] == ["grasp", "follow"]


def test_server_errors_are_retried_then_succeed(server) -> None:
    server.answers += [(503, "overloaded", 0), (500, "oops", 0), (200, NATIVE, 0)]
    plan = planner(server, retries=2).plan(IMAGE, IMAGE, INSTRUCTION)
    assert plan.planner == "vlm" and len(server.requests) == 3


def test_timeouts_are_bounded_then_fall_back(server) -> None:
    server.answers += [(200, NATIVE, 1.0), (200, NATIVE, 1.0)]
    t = time.monotonic()
    plan = planner(server, timeout=0.3, retries=1).plan(IMAGE, IMAGE, INSTRUCTION)
    assert plan.planner == "symbolic (vlm fallback)" and "no answer after 2 tries" in plan.notes[0]
    assert time.monotonic() - t < 2.0


def test_client_errors_are_not_retried(server) -> None:
    server.answers += [(401, '{"error": "bad key"}', 0), (200, NATIVE, 0)]
    with pytest.raises(PlanError, match="HTTP 401"):
        planner(server, fallback="fail").plan(IMAGE, IMAGE, INSTRUCTION)
    assert len(server.requests) == 1


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="must start with http"):
        VlmConfig("localhost:8000", "m")
    with pytest.raises(ValueError, match="fallback"):
        VlmConfig("http://x", "m", fallback="guess")
