"""``rovid bench control``: run the control loop on the sim cell in real time and measure it.

The sim runs with ``realtime = true`` so every cycle waits on the wall clock like on a real
arm; a second process keeps the other core busy. The arm circles a 7 cm radius over and
over until the time is up.
"""

from __future__ import annotations

import multiprocessing
import time
from typing import Any

import numpy as np

from drivers.poses import make_pose
from rovid.backends import build_cell, resolve_config
from rovid.control_loop import ControlLoop, LoopConfig, LoopStats
from rovid.motion import Segment, Waypoint
from rovid.safety import JointCheck, SafetyLimits


def _spin(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:
        x += 1


def _circle(start: np.ndarray, radius: float = 0.07, n: int = 24) -> Segment:
    centre = start[:3, 3] + [radius, 0, 0]
    wps = tuple(
        Waypoint(make_pose(start[:3, :3], centre + radius * np.array([-np.cos(a), np.sin(a), 0])), epsilon=0.01 if k < n else 0.003)
        for k, a in enumerate(np.linspace(0, 2 * np.pi, n + 1)[1:], start=1)
    )
    return Segment(wps, "bench circle")


def _percentiles(values: list[float], scale: float, keys: tuple[str, ...]) -> dict[str, float]:
    a = np.asarray(values) * scale
    out = {"p50": np.percentile(a, 50), "p95": np.percentile(a, 95), "p99": np.percentile(a, 99), "max": a.max(), "mean": a.mean()}
    return {k: round(float(out[k]), 4) for k in keys}


def run_control_bench(rate_hz: float = 20.0, seconds: float = 10.0, arm: str = "xarm6", busy: bool = True) -> dict[str, Any]:
    """Measure the loop for ``seconds`` at ``rate_hz`` on the sim ``arm``; returns the report."""
    config = resolve_config("sim", None, arm)
    physics_hz = max(240.0, rate_hz * np.ceil(240.0 / rate_hz))  # whole physics steps per period
    config.sections["sim"].update(realtime=True, physics_hz=float(physics_hz), objects=0, distractors=0, drawer=False)
    cell = build_cell(config)
    spinner = None
    if busy:
        spinner = multiprocessing.get_context("spawn").Process(target=_spin, args=(time.monotonic() + seconds + 30,), daemon=True)
        spinner.start()
    try:
        cell.connect()
        the_arm = next(iter(cell.arms.values()))
        the_arm.activate()
        limits = SafetyLimits()
        loop = ControlLoop(the_arm, cell.clock, limits, LoopConfig(rate_hz=rate_hz), JointCheck(the_arm.kinematics, limits))
        start, t_end = the_arm.read_state().tcp_pose, time.monotonic() + seconds
        while time.monotonic() < t_end:
            loop.execute([_circle(start)])
        return _report(loop.stats, rate_hz, seconds, arm, busy)
    finally:
        cell.close()
        if spinner is not None:
            spinner.terminate()


def _report(stats: LoopStats, rate_hz: float, seconds: float, arm: str, busy: bool) -> dict[str, Any]:
    return {
        "rate_hz": rate_hz,
        "arm": arm,
        "seconds": round(stats.cycles / rate_hz, 2),
        "cycles": stats.cycles,
        "other_core_busy": busy,
        "period_dev_ms": _percentiles([abs(d) for d in stats.period_deviation], 1e3, ("p50", "p99", "max")),
        "overruns": stats.overruns,
        "skipped": stats.skipped,
        "compute_ms": _percentiles(stats.compute, 1e3, ("p50", "p99")),
        "ik_us": _percentiles(stats.ik_us, 1.0, ("p50",)),
        "ruckig_us": _percentiles(stats.ruckig_us, 1.0, ("p50",)),
        "tracking_error_mm": _percentiles(stats.tracking_error, 1e3, ("mean", "max")),
    }


def print_control_report(r: dict[str, Any]) -> None:
    """The report for people."""
    print(f"control loop, sim {r['arm']}, {r['rate_hz']:g} Hz for {r['seconds']:g} s ({r['cycles']} cycles)"
          f"{', other core busy' if r['other_core_busy'] else ''}")
    d, c = r["period_dev_ms"], r["compute_ms"]
    print(f"  period deviation  p50 {d['p50']:.3f} ms  p99 {d['p99']:.3f} ms  max {d['max']:.3f} ms")
    print(f"  compute per cycle p50 {c['p50']:.3f} ms  p99 {c['p99']:.3f} ms   overruns {r['overruns']}  skipped {r['skipped']}")
    print(f"  IK check p50 {r['ik_us']['p50']:.0f} us   Ruckig p50 {r['ruckig_us']['p50']:.1f} us")
    print(f"  tracking error mean {r['tracking_error_mm']['mean']:.2f} mm  max {r['tracking_error_mm']['max']:.2f} mm")
