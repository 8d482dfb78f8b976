"""``rovid bench api``: the tablet API's submit-to-accept latency and event delivery on loopback.

Starts ``rovid --backend sim --skip-motion`` as a subprocess on a free ``tcp/127.0.0.1`` port
(peer mode, multicast off), submits N 640x480 PNG sketches from one client session, one at a
time, and times each submit query until its reply (the daemon decodes the PNG, extracts the
keypoints and commits the job to its journal before it replies). A subscriber on
``rovi/sim/jobs/*/events`` counts the events lost: every accepted job must publish
``queued``, ``planning`` and ``succeeded``. Each job carries its own ``client`` name so the
per-client rate limit (5 jobs/s) does not throttle the benchmark.

Targets (issue 6): submit-to-accept p99 <= 50 ms; zero events lost over 1,000 jobs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zenoh

from rovid.daemon_process import DaemonProcess
from rovid.zenoh_config import zenoh_config

EXPECTED_STATES = ("queued", "planning", "succeeded")
WIDTH, HEIGHT = 640, 480  # the sim cameras' image size
TARGET_P99_MS = 50.0


def sim_like_background(seed: int) -> np.ndarray:
    """An RGB image like the sim's top view: a wooden table with a few boxes and sensor noise."""
    rng = np.random.default_rng(seed)
    img = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    img[:] = (170, 125, 85)
    for _ in range(3):
        x, y = int(rng.integers(40, WIDTH - 120)), int(rng.integers(40, HEIGHT - 120))
        w, h = (int(v) for v in rng.integers(30, 80, 2))
        shade = int(rng.integers(60, 200))
        cv2.rectangle(img, (x, y), (x + w, y + h), (shade, shade - 20, shade - 40), -1)
    noise = rng.normal(0.0, 2.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def bench_sketches(count: int = 8, seed: int = 0) -> list[bytes]:
    """``count`` different PNG sketches (one geometric arrow each) on sim-like backgrounds, each
    checked to parse with the keypoint extractor the daemon runs at submit."""
    from rovid.keypoints import extract
    from rovid.sketch_synth import ArrowSpec, DrawOptions, Style, draw_sketch

    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        tail = (float(rng.uniform(120, 260)), float(rng.uniform(140, 340)))
        head = (tail[0] + float(rng.uniform(160, 260)), tail[1] + float(rng.uniform(-80, 80)))
        sketch = draw_sketch(sim_like_background(seed + i), [[ArrowSpec(tail, head)]],
                             DrawOptions(style=Style.GEOMETRIC, stroke_width_px=5), seed=seed + i)
        extract(sketch.image)  # raises if the daemon would refuse it
        ok, png = cv2.imencode(".png", cv2.cvtColor(sketch.image, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("OpenCV could not encode the benchmark sketch as PNG")
        out.append(png.tobytes())
    return out


def _percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


def _in_process_breakdown(sketches: list[bytes], folder: Path, reps: int = 3) -> dict[str, float | None]:
    """Where the daemon's submit time goes, measured here on the same sketches [ms, p50]: PNG
    decode, keypoint extraction, the journal's committed submit (payload file + WAL row, synchronous=NORMAL)."""
    from drivers.camera import Intrinsics
    from rovid.api import decode_sketch
    from rovid.journal import Journal
    from rovid.keypoints import extract

    k = Intrinsics(WIDTH, HEIGHT, 600.0, 600.0, WIDTH / 2, HEIGHT / 2)
    decode, keypoints, journal = [], [], []
    j = Journal(folder / "breakdown.sqlite")
    try:
        for _ in range(reps):
            for png in sketches:
                t = time.perf_counter()
                image = decode_sketch(png, "image/png", k)
                t1 = time.perf_counter()
                extract(image)
                t2 = time.perf_counter()
                j.submit(png, "image/png", "top", {"camera": "top"}, "bench", None)
                t3 = time.perf_counter()
                decode.append((t1 - t) * 1e3)
                keypoints.append((t2 - t1) * 1e3)
                journal.append((t3 - t2) * 1e3)
    finally:
        j.close()
    return {"decode_png": _percentile(decode, 50), "extract_keypoints": _percentile(keypoints, 50),
            "journal_commit": _percentile(journal, 50)}


def run_api_bench(jobs: int, drain_timeout: float = 30.0) -> dict[str, Any]:
    """Submit ``jobs`` sketches to a fresh ``--skip-motion`` daemon; latency percentiles [ms] and
    lost events. ``drain_timeout`` [s]: how long to wait for more events once none arrive."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    sketches = bench_sketches()
    events: dict[str, list[str]] = {}
    lock = threading.Lock()

    def on_event(sample: zenoh.Sample) -> None:
        try:
            e = json.loads(sample.payload.to_bytes())
            job_id, state = str(e["job_id"]), str(e["state"])
        except (ValueError, KeyError, TypeError):
            return
        with lock:
            events.setdefault(job_id, []).append(state)

    with tempfile.TemporaryDirectory(prefix="rovid-bench-api-") as tmp:
        folder = Path(tmp)
        breakdown = _in_process_breakdown(sketches, folder)
        daemon = DaemonProcess(folder, "--skip-motion")
        session = zenoh.open(zenoh_config(connect=[daemon.endpoint]))
        try:
            daemon.launch(session, timeout=90.0)
            sub = session.declare_subscriber("rovi/sim/jobs/*/events", on_event)
            latencies: list[float] = []
            accepted: list[str] = []
            errors: dict[str, int] = {}
            t_start = time.perf_counter()
            for i in range(jobs):
                attachment = json.dumps({"camera": "top", "client": f"bench-{i}", "request_id": f"bench-{i}"})
                t = time.perf_counter()
                replies = [r.ok for r in session.get("rovi/sim/jobs/submit", payload=sketches[i % len(sketches)],
                                                     encoding=zenoh.Encoding.IMAGE_PNG, attachment=attachment,
                                                     timeout=10.0) if r.ok is not None]
                dt = (time.perf_counter() - t) * 1e3
                reply = json.loads(replies[0].payload.to_bytes()) if replies else {"error": {"code": "timeout"}}
                if "job_id" in reply:
                    latencies.append(dt)
                    accepted.append(reply["job_id"])
                else:
                    code = reply["error"]["code"]
                    errors[code] = errors.get(code, 0) + 1
            submit_s = time.perf_counter() - t_start
            drain_start = time.perf_counter()
            last_count, last_change = -1, time.monotonic()
            while time.monotonic() - last_change < drain_timeout:
                with lock:
                    done = sum(1 for j in accepted if "succeeded" in events.get(j, ()) or "failed" in events.get(j, ()))
                    count = sum(len(v) for v in events.values())
                if done == len(accepted):
                    break
                if count != last_count:
                    last_count, last_change = count, time.monotonic()
                time.sleep(0.1)
            drain_s = time.perf_counter() - drain_start
            time.sleep(0.3)  # a last event in flight
            sub.undeclare()
        finally:
            session.close()
            daemon.terminate()
    with lock:
        lost = sum(1 for j in accepted for s in EXPECTED_STATES if s not in events.get(j, ()))
        finals: dict[str, int] = {}
        for j in accepted:
            final = next((s for s in reversed(events.get(j, ())) if s in ("succeeded", "failed")), "none")
            finals[final] = finals.get(final, 0) + 1
    return {
        "submit_accept_ms": {"p50": _percentile(latencies, 50), "p99": _percentile(latencies, 99),
                             "max": round(max(latencies), 2) if latencies else None},
        "events_lost": lost,
        "jobs": jobs,
        "accepted": len(accepted),
        "rejected": errors,
        "final_states": finals,
        "payload_bytes": int(np.mean([len(s) for s in sketches])),
        "submit_s": round(submit_s, 1),
        "drain_s": round(drain_s, 1),
        "in_process_ms": breakdown,
        "targets_met": bool(latencies) and _percentile(latencies, 99) <= TARGET_P99_MS and lost == 0 and not errors,
    }


def print_api_report(report: dict[str, Any]) -> None:
    from rovid.console import print_table

    lat, bd = report["submit_accept_ms"], report["in_process_ms"]
    print_table(["metric", "value", "target"], [
        ["jobs (accepted)", f"{report['jobs']} ({report['accepted']})", ""],
        ["submit-to-accept p50", f"{lat['p50']} ms", ""],
        ["submit-to-accept p99", f"{lat['p99']} ms", f"<= {TARGET_P99_MS:g} ms"],
        ["submit-to-accept max", f"{lat['max']} ms", ""],
        ["events lost", report["events_lost"], "0"],
        ["rejected", ", ".join(f"{k}: {v}" for k, v in report["rejected"].items()) or "none", "none"],
        ["final states", ", ".join(f"{k}: {v}" for k, v in report["final_states"].items()), ""],
        ["submitting / draining", f"{report['submit_s']} s / {report['drain_s']} s", ""],
    ])
    print(f"\nsketch PNG {report['payload_bytes'] / 1024:.0f} KiB; in-process p50 per submit: decode "
          f"{bd['decode_png']} ms, keypoints {bd['extract_keypoints']} ms, journal commit {bd['journal_commit']} ms")
    print("targets met" if report["targets_met"] else "TARGETS NOT MET")


def add_bench_api_parser(benches: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = benches.add_parser("api", help="the tablet API on loopback: submit-to-accept latency, events lost (motion skipped)")
    p.add_argument("--jobs", type=int, default=1000, help="sketches to submit (default 1000)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=run_bench_api)
    return p


def run_bench_api(args: argparse.Namespace) -> int:
    from rovid.console import print_json

    if args.jobs < 1:
        print(f"rovid bench api: error: --jobs must be >= 1, got {args.jobs}", file=sys.stderr)
        return 2
    report = run_api_bench(args.jobs)
    if args.json:
        print_json(report)
    else:
        print_api_report(report)
    return 0 if report["targets_met"] else 1
