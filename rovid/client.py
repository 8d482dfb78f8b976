"""The reference client: ``rovid submit / jobs / cancel / estop / snapshot`` over Zenoh.

Each command opens one session, asks one thing, prints the answer (``--json`` for machines)
and exits with a status a script can use: 0 done, 1 the job or request failed, 2 bad usage or
no daemon answering.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import zenoh

from rovid.zenoh_config import add_zenoh_args, config_from_args

ENCODINGS = {".png": zenoh.Encoding.IMAGE_PNG, ".jpg": zenoh.Encoding.IMAGE_JPEG, ".jpeg": zenoh.Encoding.IMAGE_JPEG,
             ".json": zenoh.Encoding.APPLICATION_JSON}
FINAL = ("succeeded", "failed", "cancelled", "interrupted")


class NoAnswer(RuntimeError):
    """No daemon answered the query in time."""


def ask(session: zenoh.Session, key: str, payload: bytes | None = None, encoding: zenoh.Encoding | None = None,
        attachment: dict[str, Any] | bytes | None = None, timeout: float = 10.0) -> zenoh.Sample:
    """The first reply to a query on ``key``; a dict attachment goes as JSON, bytes as they are."""
    kwargs: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
    if encoding is not None:
        kwargs["encoding"] = encoding
    if attachment is not None:
        kwargs["attachment"] = attachment if isinstance(attachment, bytes) else json.dumps(attachment)
    for reply in session.get(key, **kwargs):
        if reply.ok is not None:
            return reply.ok
    raise NoAnswer(f"no rovid daemon answered {key} within {timeout:g} s (is it running, and reachable at --connect?)")


def ask_json(session: zenoh.Session, key: str, **kw: Any) -> dict[str, Any]:
    return json.loads(ask(session, key, **kw).payload.to_bytes())


def add_client_parsers(sub: argparse._SubParsersAction) -> None:
    """Register the client commands on the top-level parser."""
    def common(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
        p.add_argument("--cell", default="sim", help="the cell's name (key prefix rovi/<cell>; default sim)")
        p.add_argument("--json", action="store_true")
        p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the daemon's answer")
        add_zenoh_args(p)
        return p

    p = common(sub.add_parser("submit", help="send a sketch (PNG/JPEG/stroke JSON) to the daemon as a job"))
    p.add_argument("sketch", type=Path)
    p.add_argument("--camera", default="top")
    p.add_argument("--style", choices=("geometric", "loose"))
    p.add_argument("--arm", help="the arm undigited symbols go to (default: the cell's first)")
    p.add_argument("--planner", choices=("symbolic", "vlm"), help="default: the daemon's (vlm where it has one configured)")
    p.add_argument("--request-id")
    p.add_argument("--wait", action="store_true", help="follow the job's events until it ends; exit status from its outcome")
    p.set_defaults(func=cmd_submit)
    common(sub.add_parser("jobs", help="list the daemon's jobs")).set_defaults(func=cmd_jobs)
    p = common(sub.add_parser("cancel", help="cancel a queued or running job"))
    p.add_argument("job_id")
    p.set_defaults(func=cmd_cancel)
    p = common(sub.add_parser("estop", help="emergency-stop every arm of the cell (or --release)"))
    p.add_argument("--release", action="store_true")
    p.set_defaults(func=cmd_estop)
    p = common(sub.add_parser("snapshot", help="save a camera's full-resolution frame (the image to draw on)"))
    p.add_argument("--camera", default="top")
    p.add_argument("-o", "--out", type=Path, default=Path("frame.png"))
    p.set_defaults(func=cmd_snapshot)


def _session(args: argparse.Namespace) -> zenoh.Session:
    conf = config_from_args(args)
    return zenoh.open(conf)


def _print(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    print(json.dumps(obj) if args.json else text)


def cmd_submit(args: argparse.Namespace) -> int:
    encoding = ENCODINGS.get(args.sketch.suffix.lower())
    if encoding is None:
        print(f"rovid submit: {args.sketch} is not .png, .jpg or .json", file=sys.stderr)
        return 2
    attachment = {"camera": args.camera, "style": args.style, "arm": args.arm, "planner": args.planner,
                  "request_id": args.request_id or f"cli-{time.time_ns()}"}
    prefix = f"rovi/{args.cell}"
    with _session(args) as session:
        events: list[dict[str, Any]] = []
        sub = session.declare_subscriber(f"{prefix}/jobs/*/events", lambda s: events.append(json.loads(s.payload.to_bytes()))) \
            if args.wait else None  # before submitting: the job's first events follow the reply at once
        reply = ask_json(session, f"{prefix}/jobs/submit", payload=args.sketch.read_bytes(), encoding=encoding,
                         attachment=attachment, timeout=args.timeout)
        if "error" in reply:
            _print(args, reply, f"rejected ({reply['error']['code']}): {reply['error']['message']}")
            return 1
        job_id = reply["job_id"]
        if sub is None:
            _print(args, reply, f"job {job_id} {reply['state']}")
            return 0
        try:
            record = _follow(args, session, events, job_id, prefix)
        finally:
            sub.undeclare()
    final = record.get("state", "unknown")
    reason = f": {record['reason']}" if record.get("reason") else ""
    _print(args, record, f"\njob {job_id} {final}{reason}")
    return 0 if final == "succeeded" else 1


def _follow(args: argparse.Namespace, session: zenoh.Session, events: list[dict[str, Any]], job_id: str, prefix: str,
            poll: float = 5.0) -> dict[str, Any]:
    """Draw the job's events as a progress bar until it ends; its final record. Every ``poll``
    seconds the record is asked for too, so a missed event cannot hang the client and a
    daemon that went away ends it with ``NoAnswer``."""
    shown, last_poll = 0, time.monotonic()
    while True:
        mine = [e for e in list(events) if e.get("job_id") == job_id]
        for e in mine[shown:]:
            if not args.json:
                _bar(e)
        shown = len(mine)
        if any(e.get("state") in FINAL for e in mine):
            break
        if time.monotonic() - last_poll > poll:
            last_poll = time.monotonic()
            if ask_json(session, f"{prefix}/jobs/{job_id}", timeout=args.timeout).get("state") in FINAL:
                break
        time.sleep(0.1)
    return ask_json(session, f"{prefix}/jobs/{job_id}", timeout=args.timeout)


def _bar(e: dict[str, Any], width: int = 30) -> None:
    filled = int(round(width * float(e.get("progress", 0.0))))
    step = f" step {e['step']}/{e['steps']}" if e.get("steps") else ""
    sys.stdout.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {e['state']}{step}".ljust(70))
    sys.stdout.flush()


def cmd_jobs(args: argparse.Namespace) -> int:
    with _session(args) as session:
        reply = ask_json(session, f"rovi/{args.cell}/jobs", timeout=args.timeout)
    lines = [f"{j['job_id']}  {j['state']:<11} {time.strftime('%H:%M:%S', time.localtime(j['created']))}  {j['reason']}"
             for j in reply.get("jobs", [])]
    _print(args, reply, "\n".join(lines) or "no jobs")
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    with _session(args) as session:
        reply = ask_json(session, f"rovi/{args.cell}/jobs/{args.job_id}/cancel", timeout=args.timeout)
    if "error" in reply:
        _print(args, reply, f"not cancelled ({reply['error']['code']}): {reply['error']['message']}")
        return 1
    _print(args, reply, f"job {reply['job_id']} {reply['state']}")
    return 0


def cmd_estop(args: argparse.Namespace) -> int:
    key = f"rovi/{args.cell}/estop" + ("/release" if args.release else "")
    with _session(args) as session:
        reply = ask_json(session, key, timeout=args.timeout)
    if "error" in reply:
        _print(args, reply, f"failed: {reply['error']['message']}")
        return 1
    _print(args, reply, "e-stop ENGAGED: all motion stopped" if reply.get("estop") else "e-stop released")
    return 0


def cmd_snapshot(args: argparse.Namespace) -> int:
    with _session(args) as session:
        sample = ask(session, f"rovi/{args.cell}/cameras/{args.camera}/snapshot", timeout=args.timeout)
    if str(sample.encoding).startswith("application/json"):
        err = json.loads(sample.payload.to_bytes())
        _print(args, err, f"no snapshot ({err['error']['code']}): {err['error']['message']}")
        return 1
    args.out.write_bytes(sample.payload.to_bytes())
    meta = json.loads(sample.attachment.to_bytes()) if sample.attachment is not None else {}
    _print(args, {**meta, "file": str(args.out)}, f"saved {args.out} ({meta.get('width')}x{meta.get('height')}, camera {args.camera})")
    return 0
