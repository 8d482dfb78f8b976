"""The ``vlm`` planner: any OpenAI-compatible chat-completions endpoint with image input.

GPT-4o, or a local vLLM / Ollama / llama.cpp server with LLaVA or Qwen-VL, set by base URL,
model and the name of the environment variable holding the API key. The prompt follows the
paper's structure (describe each drawn symbol, ``Task:``, a natural-language plan, then code)
and lists the keypoint variables the code may use. Answers in the RoVI Book's format
(``grasp(starting_point1)``, ``move(starting_point1, waypoint1, ending_point1)``,
``Release_gripper()``) are accepted as they are. The code is parsed and validated by
``rovid.program`` and never executed. Timeouts and 5xx answers are retried a bounded number
of times; then the configured fallback applies (``symbolic``: the offline plan, or ``fail``).
"""

from __future__ import annotations

import base64
import json
import logging
import os
import re
import time
import urllib.error
import urllib.request
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from rovid.instruction import Arrow, Instruction
from rovid.planner import Plan, PlanError, SymbolicPlanner
from rovid.program import ProgramError, keypoint_variables, parse_program, symbol_suffix
from rovid.skills import SKILLS
from rovid.targets import StepTargets

log = logging.getLogger(__name__)

SYSTEM_PROMPT = """You are the planner of a robot arm that is instructed by drawings on its camera image \
(Robotic Visual Instructions). An arrow means: grasp the object at the tail, carry it along the shaft, \
put it down at the head. A circle marks an affordance point: an object to pick up, a pivot to rotate about \
(a short curved arrow beside the circle gives the rotation), or a point to press. Colours give the order of \
steps: green is step 1, blue step 2, pink step 3. A digit next to a symbol names the arm (1 or 2).

Answer in exactly this structure:
Symbols: one line per drawn symbol saying what it marks in the scene.
Task: one sentence naming the task.
Plan: numbered sub-goals in order, one per line.
Code:
```python
<one skill call per line, using only the skills and keypoint variables listed below>
```"""


@dataclass(frozen=True)
class VlmConfig:
    """Endpoint ``base_url`` (e.g. ``http://localhost:8000/v1``), ``model``, the environment
    variable with the API key (may be unset for local servers), ``timeout`` [s] per request,
    ``retries`` after the first try, ``backoff`` [s] doubled per retry, ``fallback``."""

    base_url: str
    model: str
    api_key_env: str = "ROVID_VLM_API_KEY"
    timeout: float = 30.0
    retries: int = 2
    backoff: float = 0.5
    fallback: str = "symbolic"
    max_tokens: int = 1024

    def __post_init__(self) -> None:
        if not re.match(r"^https?://", self.base_url):
            raise ValueError(f"base_url: '{self.base_url}' must start with http:// or https://")
        if self.fallback not in ("symbolic", "fail"):
            raise ValueError(f"fallback: '{self.fallback}' must be 'symbolic' or 'fail'")
        if self.timeout <= 0 or self.retries < 0:
            raise ValueError(f"timeout {self.timeout} s must be > 0 and retries {self.retries} >= 0")


class VlmPlanner:
    """Plans with a vision-language model; see the module docstring."""

    name = "vlm"

    def __init__(self, config: VlmConfig):
        self.config = config
        self.symbolic = SymbolicPlanner()

    def plan(self, observation: NDArray[np.uint8], sketch: NDArray[np.uint8], instruction: Instruction,
             targets: tuple[StepTargets, ...] | None = None) -> Plan:
        try:
            answer = self._ask(observation, sketch, instruction)
            return parse_answer(answer, instruction)
        except (PlanError, ProgramError) as e:
            if self.config.fallback == "fail":
                raise PlanError(f"vlm planner: {e}") from e
            log.warning("vlm planner failed (%s); using the symbolic plan", e)
            fallback = self.symbolic.plan(observation, sketch, instruction, targets)
            return Plan(fallback.task, fallback.steps, fallback.code, fallback.calls, "symbolic (vlm fallback)",
                        (f"vlm failed: {e}",))

    def _ask(self, observation: NDArray[np.uint8], sketch: NDArray[np.uint8], instruction: Instruction) -> str:
        body = json.dumps({
            "model": self.config.model,
            "max_tokens": self.config.max_tokens,
            "temperature": 0,
            "messages": [
                {"role": "system", "content": SYSTEM_PROMPT},
                {"role": "user", "content": [
                    {"type": "text", "text": "The robot's camera image:"},
                    {"type": "image_url", "image_url": {"url": _data_url(observation)}},
                    {"type": "text", "text": "The same image with the drawn instruction:"},
                    {"type": "image_url", "image_url": {"url": _data_url(sketch)}},
                    {"type": "text", "text": user_prompt(instruction)},
                ]},
            ],
        }).encode()
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.config.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        url = self.config.base_url.rstrip("/") + "/chat/completions"
        last: Exception | None = None
        for attempt in range(self.config.retries + 1):
            if attempt:
                time.sleep(self.config.backoff * 2 ** (attempt - 1))
            try:
                with urllib.request.urlopen(urllib.request.Request(url, body, headers), timeout=self.config.timeout) as r:
                    return _content(json.loads(r.read()))
            except urllib.error.HTTPError as e:
                last = e
                if e.code < 500 and e.code != 429:
                    raise PlanError(f"{url} answered HTTP {e.code}: {e.read()[:200].decode(errors='replace')}") from e
            except (urllib.error.URLError, TimeoutError, ConnectionError, json.JSONDecodeError) as e:
                last = e
            log.warning("vlm request %d/%d failed: %s", attempt + 1, self.config.retries + 1, last)
        raise PlanError(f"{url}: no answer after {self.config.retries + 1} tries ({last})")


def user_prompt(instruction: Instruction) -> str:
    """The text part of the request: skills and the keypoint variables with their pixels."""
    lines = ["Skills (arguments in order):"]
    for s in SKILLS.values():
        lines.append(f"  {s.name}({', '.join(f'{p.name}: {p.type.value}' for p in s.params)})")
    lines.append("Keypoint variables found in the drawing (pixel x, y):")
    variables = keypoint_variables(instruction)
    for step in instruction.steps:
        for j, sym in enumerate(step.symbols, start=1):
            s = symbol_suffix(step.step, j, len(step.symbols))
            arm = f", arm {sym.arm}" if sym.arm else ""
            if isinstance(sym, Arrow):
                lines.append(f"  {step.color} arrow{arm}: tail{s} at ({sym.tail[0]:.0f}, {sym.tail[1]:.0f}), "
                             f"waypoints{s} ({len(sym.waypoints)} points), head{s} at ({sym.head[0]:.0f}, {sym.head[1]:.0f})")
            else:
                rot = f", angle{s} (the rotation its curved arrow shows, radians)" if f"angle{s}" in variables else ""
                lines.append(f"  {step.color} circle{arm}: center{s} at ({sym.center[0]:.0f}, {sym.center[1]:.0f}){rot}")
    return "\n".join(lines)


def parse_answer(text: str, instruction: Instruction) -> Plan:
    """Task, plan and code out of a model's answer; the code validated against the sketch."""
    code_match = re.search(r"```(?:python|py)?\s*\n(.*?)```", text, re.S)
    if code_match:
        code = code_match.group(1)
    else:
        after = re.split(r"^\s*code\s*:\s*$", text, flags=re.I | re.M)
        if len(after) < 2:
            raise PlanError("the answer has no code block (```python ... ```) and no 'Code:' section")
        code = after[1]
    task_match = re.search(r"^\s*\**task\**\s*:\s*(.+)$", text, re.I | re.M)
    if not task_match:
        raise PlanError("the answer has no 'Task:' line")
    plan_part = re.split(r"^\s*\**plan\**\s*:", text, flags=re.I | re.M)
    steps = []
    if len(plan_part) > 1:
        for line in plan_part[1].splitlines():
            if re.match(r"^\s*\**code", line, re.I) or line.strip().startswith("```"):
                break
            m = re.match(r"^\s*(?:\d+[.)]|[-*])\s*(.+)$", line)
            if m:
                steps.append(m.group(1).strip())
    calls = parse_program(code.strip(), keypoint_variables(instruction))
    symbols = tuple(line.strip() for line in text.split("Task:")[0].splitlines() if line.strip())
    return Plan(task_match.group(1).strip(), tuple(steps), code.strip(), tuple(calls), "vlm", symbols)


def _content(reply: dict) -> str:
    try:
        content = reply["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError) as e:
        raise PlanError(f"the endpoint's reply has no choices[0].message.content: {str(reply)[:200]}") from e
    if isinstance(content, list):  # some servers return content parts
        content = "".join(part.get("text", "") for part in content if isinstance(part, dict))
    if not isinstance(content, str) or not content.strip():
        raise PlanError("the model's answer is empty")
    return content


def _data_url(rgb: NDArray[np.uint8]) -> str:
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise PlanError("could not encode the image as PNG")
    return "data:image/png;base64," + base64.b64encode(png.tobytes()).decode()
