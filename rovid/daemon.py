"""The rovid daemon: tablets send sketch jobs over Zenoh; each arm runs one job at a time.

Jobs are queued FIFO per arm (``rovid.job_queue``): a job starts when every arm its sketch
moves is free, so jobs on different arms of a dual-arm cell run side by side, each in its own
thread with its own ``Pipeline`` over the cell's shared control loops.

Keys (``<cell>`` is the cell's name; README lists every payload):
  queryable  rovi/<cell>/jobs/submit            sketch in, {"job_id", "state"} or {"error"} out
  queryable  rovi/<cell>/jobs                   the job list
  queryable  rovi/<cell>/jobs/<id>              one job record
  queryable  rovi/<cell>/jobs/<id>/cancel       cancel a queued or running job
  publisher  rovi/<cell>/jobs/<id>/events       one JSON object per job change
  publisher  rovi/<cell>/arms/<arm>/state       arm state at the control rate
  publisher  rovi/<cell>/cameras/<cam>/preview  JPEG previews
  queryable  rovi/<cell>/cameras/<cam>/snapshot full-resolution PNG, intrinsics in the attachment
  queryable  rovi/<cell>/estop, .../estop/release
  token      rovi/<cell>/alive
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zenoh

from drivers.cell import Cell
from drivers.errors import DriverError
from drivers.poses import matrix_to_quat
from rovid.api import MAX_PAYLOAD, ApiError, RateLimiter, SubmitOptions, decode_sketch, parse_options
from rovid.backends import build_cell, resolve_config
from rovid.job_queue import ArmQueue
from rovid.journal import FINAL, Journal, JobRecord
from rovid.keypoints import extract
from rovid.instruction import Instruction, KeypointError
from rovid.pipeline import JobEvent, JobFailed, Pipeline, PipelineConfig, arms_for
from rovid.planner import PlanError, Planner, SymbolicPlanner
from rovid.program import ProgramError
from rovid.vlm import VlmConfig, VlmPlanner
from rovid.sd_notify import notify, watchdog_interval

log = logging.getLogger("rovid.daemon")
JSON = zenoh.Encoding.APPLICATION_JSON


@dataclass(frozen=True)
class DaemonConfig:
    """How the daemon runs: backend and cell file, journal path, Zenoh config, limits, rates [Hz]."""

    backend: str = "sim"
    config: str | None = None
    journal: str = "rovid-journal.sqlite"
    zenoh: zenoh.Config | None = None
    max_payload: int = MAX_PAYLOAD
    rate_limit: float = 5.0
    rate_burst: int = 20
    state_hz: float = 20.0
    preview_hz: float = 0.5
    skip_motion: bool = False  # plan jobs but do not move (API benchmarks, dry runs)
    keep_payloads: int = 1000  # finished jobs whose sketches the journal keeps (records, hashes and events stay)


@dataclass
class _Job:
    """A job that holds its arms: its pipeline and the thread running it."""

    job_id: str
    pipeline: Pipeline
    thread: threading.Thread | None = None


class Daemon:
    """Owns the cell, the pipeline, the journal and the Zenoh session."""

    def __init__(self, config: DaemonConfig):
        self.config = config
        cell_config = resolve_config(config.backend, config.config)
        if config.backend == "sim":  # people watch a daemon's arm; frames must not freeze the control loops
            cell_config.sections.setdefault("sim", {}).update(realtime=True, render="process")
        self.cell: Cell = build_cell(cell_config)
        self.planners: dict[str, Planner] = {"symbolic": SymbolicPlanner()}
        vlm = cell_config.sections.get("vlm")
        if vlm is not None:
            self.planners["vlm"] = VlmPlanner(_vlm_config(vlm, cell_config.source))
        self.prefix = f"rovi/{self.cell.name}"
        self.journal = Journal(config.journal)
        self.limiter = RateLimiter(config.rate_limit, config.rate_burst)
        self.base: Pipeline | None = None  # all arms: parks them at start, owns the shared control loops
        self.session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._stop = threading.Event()
        self._work = threading.Event()
        self._estop = threading.Event()
        self._queue = ArmQueue()
        self._lock = threading.Lock()  # guards _jobs and _parsed
        self._jobs: dict[str, _Job] = {}  # running jobs by id
        self._parsed: dict[str, Instruction] = {}  # instructions parsed at submit, by job id (until the job runs)
        self._threads: list[threading.Thread] = []

    # -- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        interrupted = self.journal.recover()
        if interrupted:
            log.warning("jobs interrupted by the last shutdown: %s", ", ".join(interrupted))
        self._prune()
        self.cell.connect()
        self.base = Pipeline(self.cell, config=PipelineConfig())
        for arm in self.cell.arms:
            self.base.loop(arm)  # activate every arm; job pipelines share these loops
        self.base.observe()  # park the arms so snapshots show the table
        self._requeue()
        self.session = zenoh.open(self.config.zenoh or zenoh.Config())
        self._declare()
        threads = [(self._worker, "jobs"), (self._telemetry, "telemetry")]
        if self.config.preview_hz > 0:
            threads.append((self._preview_loop, "previews"))
        for target, name in threads:
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self._work.set()
        notify("READY=1")
        self._status()
        log.info("rovid ready: cell %s, keys %s/**, journal %s", self.cell.name, self.prefix, self.config.journal)

    def install_signal_handlers(self) -> None:
        """SIGTERM / SIGINT ask for a controlled shutdown."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self._stop.set())

    def serve(self) -> None:
        """Block until SIGTERM / SIGINT, sending systemd watchdog pings and checkpointing the
        journal meanwhile."""
        interval = watchdog_interval() or 1.0
        while not self._stop.wait(interval):
            self.journal.checkpoint()
            dead = [t.name for t in self._threads if not t.is_alive()]
            if dead:  # no more pings: systemd's watchdog kills and restarts a daemon that cannot run jobs
                log.error("thread(s) %s died; withholding the systemd watchdog ping", ", ".join(dead))
            elif watchdog_interval():
                notify("WATCHDOG=1")
        self.shutdown()

    def shutdown(self) -> None:
        """Stop motion, finish journal writes, close the session and the cell (within ~2 s)."""
        notify("STOPPING=1")
        self._stop.set()
        self._work.set()
        with self._lock:
            running = list(self._jobs.values())
        for job in running:
            job.pipeline.cancel()
        deadline = time.monotonic() + 1.5
        for t in [*self._threads, *(j.thread for j in running if j.thread is not None)]:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        for job in running:
            record = self.journal.get(job.job_id)
            if record is not None and record.state not in FINAL:
                self._record(JobEvent(job.job_id, "interrupted", reason="the daemon was stopped during the job"))
        for entity in self._declared:
            entity.undeclare()
        if self.session is not None:
            self.session.close()
        try:
            self.cell.close()
        except DriverError as e:
            log.error("closing the cell: %s", e)
        self.journal.close()
        log.info("rovid stopped")

    # -- Zenoh --------------------------------------------------------------------------------
    def _declare(self) -> None:
        s, p = self.session, self.prefix
        if s is None:
            raise RuntimeError("declare before the session is open")
        self._declared += [
            s.declare_queryable(f"{p}/jobs/**", self._on_jobs_query),
            s.declare_queryable(f"{p}/estop", self._on_estop),
            s.declare_queryable(f"{p}/estop/release", self._on_estop_release),
            s.liveliness().declare_token(f"{p}/alive"),
        ]
        for cam in self.cell.cameras:
            self._declared.append(s.declare_queryable(f"{p}/cameras/{cam}/snapshot", self._snapshot_handler(cam)))

    def _publish(self, key: str, payload: bytes, encoding: zenoh.Encoding = JSON) -> None:
        if self.session is None or self._stop.is_set() and not key.endswith("/events"):
            return
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key, encoding=encoding, reliability=zenoh.Reliability.RELIABLE,
                                                                         congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(payload)

    def _reply(self, query: zenoh.Query, body: dict[str, Any], attachment: bytes | None = None) -> None:
        query.reply(query.key_expr, json.dumps(body), encoding=JSON, attachment=attachment)

    def _on_jobs_query(self, query: zenoh.Query) -> None:
        parts = str(query.key_expr)[len(self.prefix) + 1:].split("/")
        try:
            if parts == ["jobs", "submit"]:
                self._reply(query, self._submit(query))
            elif parts == ["jobs"]:
                self._reply(query, {"jobs": [self._public(r.to_dict()) for r in self.journal.jobs()]})
            elif len(parts) == 2:
                record = self.journal.get(parts[1])
                if record is None:
                    raise ApiError("unknown_job", f"no job {parts[1]!r}")
                self._reply(query, {**self._public(record.to_dict()), "events": self.journal.events(parts[1])})
            elif len(parts) == 3 and parts[2] == "cancel":
                self._reply(query, self._cancel(parts[1]))
            else:
                raise ApiError("unknown_key", f"{query.key_expr} is not a rovid key; see README 'Zenoh API'")
        except ApiError as e:
            self._reply(query, e.to_reply())
        except Exception as e:  # a reply, never a crash: log it with its traceback
            log.exception("query %s failed", query.key_expr)
            self._reply(query, ApiError("internal", f"internal error: {type(e).__name__}: {e}").to_reply())

    @staticmethod
    def _public(record: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in record.items() if k != "result" or v is not None}

    def _submit(self, query: zenoh.Query) -> dict[str, Any]:
        if self._estop.is_set():
            raise ApiError("estop_engaged", f"the e-stop is engaged; release it with {self.prefix}/estop/release first")
        attachment = query.attachment.to_bytes() if query.attachment is not None else None
        options = parse_options(attachment, list(self.cell.cameras), list(self.cell.arms))
        if options.planner is not None and options.planner not in self.planners:
            raise ApiError("planner_unavailable", f"this daemon has no '{options.planner}' planner (no [vlm] section in its "
                           f"cell config); use planner null or one of {sorted(self.planners)}", planners=sorted(self.planners))
        self.limiter.check(options.client)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        encoding = str(query.encoding) if query.encoding is not None else ""
        sketch = decode_sketch(payload, encoding, self.cell.cameras[options.camera].intrinsics, self.config.max_payload)
        try:
            instruction = extract(sketch)
        except KeypointError as e:
            raise ApiError("unparsable_sketch", str(e), code_detail=e.code,
                           region=e.region.to_list() if e.region else None) from e
        arms = self._arms(instruction, options)
        record, created = self.journal.submit(payload, encoding, options.camera, options.__dict__, options.client, options.request_id)
        if created:
            with self._lock:
                self._parsed[record.job_id] = instruction  # the job thread need not parse it again
            self._publish(f"{self.prefix}/jobs/{record.job_id}/events", json.dumps(JobEvent(record.job_id, "queued").to_dict()).encode())
            self._queue.add(record.job_id, arms)
            log.info("job %s queued: client %s, camera %s, arm(s) %s, %d step(s), %d bytes %s", record.job_id, options.client,
                     options.camera, ",".join(sorted(arms)), len(instruction.steps), len(payload), encoding)
            self._work.set()
        return {"job_id": record.job_id, "state": record.state}

    def _arms(self, instruction: Instruction, options: SubmitOptions) -> frozenset[str]:
        try:
            return arms_for(instruction, list(self.cell.arms), options.arm)
        except JobFailed as e:
            raise ApiError("unknown_arm", str(e), arms=list(self.cell.arms)) from e

    def _requeue(self) -> None:
        """Queue the jobs the journal holds as queued (from before a restart), parsing them again."""
        for job_id in self.journal.queued():
            record = self.journal.get(job_id)
            try:
                if record is None:
                    continue
                instruction = extract(self._sketch(job_id, record))
                self._queue.add(job_id, self._arms(instruction, SubmitOptions(record.camera, arm=record.options.get("arm"))))
                with self._lock:
                    self._parsed[job_id] = instruction
            except (ApiError, KeypointError) as e:
                self._record(JobEvent(job_id, "failed", reason=f"on restart: {e}"))

    def _sketch(self, job_id: str, record: JobRecord) -> np.ndarray | dict[str, Any]:
        try:
            payload = self.journal.payload(job_id)
        except (KeyError, ValueError) as e:
            raise ApiError("payload_lost", str(e).strip("'\"")) from e
        return decode_sketch(payload, record.encoding, self.cell.cameras[record.camera].intrinsics, self.config.max_payload)

    def _cancel(self, job_id: str) -> dict[str, Any]:
        record = self.journal.get(job_id)
        if record is None:
            raise ApiError("unknown_job", f"no job {job_id!r}")
        with self._lock:
            job = self._jobs.get(job_id)
        if job is not None:
            job.pipeline.cancel()
            return {"job_id": job_id, "state": "cancelling"}
        if self._queue.remove(job_id):
            with self._lock:
                self._parsed.pop(job_id, None)
            self._record(JobEvent(job_id, "cancelled", reason="cancelled by request before it ran"))
            return {"job_id": job_id, "state": "cancelled"}
        raise ApiError("not_cancellable", f"job {job_id} is {record.state}; only queued or running jobs can be cancelled")

    def _on_estop(self, query: zenoh.Query) -> None:
        self._estop.set()
        if self.base is not None:
            self.base.emergency_stop()
        log.error("E-STOP requested over Zenoh")
        self._reply(query, {"estop": True})

    def _on_estop_release(self, query: zenoh.Query) -> None:
        try:
            for name, arm in self.cell.arms.items():
                arm.clear_fault()
                arm.activate()
                if self.base is not None and name in self.base.loops:
                    self.base.loops[name].release_estop()
            self._estop.clear()
            self._work.set()
            self._reply(query, {"estop": False})
        except DriverError as e:
            self._reply(query, ApiError("estop_release_failed", str(e)).to_reply())

    def _snapshot_handler(self, camera: str):
        def handle(query: zenoh.Query) -> None:
            try:
                frame = self.cell.cameras[camera].read(timeout=2.0)
                ok, png = cv2.imencode(".png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
                k = self.cell.cameras[camera].intrinsics
                meta = {"camera": camera, "serial": self.cell.cameras[camera].serial, "time": frame.timestamp,
                        "frame_number": frame.frame_number, "width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy,
                        "cx": k.cx, "cy": k.cy, "model": k.model, "coeffs": list(k.coeffs)}
                query.reply(query.key_expr, png.tobytes(), encoding=zenoh.Encoding.IMAGE_PNG, attachment=json.dumps(meta))
            except ApiError as e:
                self._reply(query, e.to_reply())
            except DriverError as e:
                self._reply(query, ApiError("camera_error", str(e)).to_reply())
        return handle

    # -- jobs ------------------------------------------------------------------------------------
    def _record(self, event: JobEvent, plan: dict[str, Any] | None = None, result: dict[str, Any] | None = None) -> None:
        d = event.to_dict()
        if event.state in FINAL:
            level = logging.INFO if event.state == "succeeded" else logging.WARNING
            log.log(level, "job %s %s%s", event.job_id, event.state, f": {event.reason}" if event.reason else "")
        self.journal.update(event.job_id, d, plan, result)
        self._publish(f"{self.prefix}/jobs/{event.job_id}/events", json.dumps(d).encode())

    def _worker(self) -> None:
        """Start every queued job whose arms are free, each on its own thread."""
        while not self._stop.is_set():
            self._work.wait(timeout=1.0)
            self._work.clear()
            if self._estop.is_set() or self._stop.is_set() or self.base is None:
                continue
            for queued in self._queue.take_ready():
                record = self.journal.get(queued.job_id)
                if record is None:
                    self._queue.finish(queued.job_id)
                    continue
                config = PipelineConfig(camera=record.camera)
                pipeline = Pipeline(self.cell, self.planners[record.options.get("planner") or self._default_planner()],
                                    config=config, loops=self.base.loops, arms=queued.arms,
                                    default_arm=record.options.get("arm"))
                job = _Job(queued.job_id, pipeline)
                job.thread = threading.Thread(target=self._run_job, args=(job, record), name=f"job-{queued.job_id[:8]}",
                                              daemon=True)
                with self._lock:
                    self._jobs[job.job_id] = job
                log.info("job %s started on arm(s) %s", job.job_id, ",".join(pipeline.arms))
                self._status()  # before the thread starts: a short job could finish first and the line skip it
                job.thread.start()

    def _default_planner(self) -> str:
        """A job with planner null: the VLM where one is configured, else the symbolic planner."""
        return "vlm" if "vlm" in self.planners else "symbolic"

    def _run_job(self, job: _Job, record: JobRecord) -> None:
        job_id = job.job_id
        with self._lock:
            instruction = self._parsed.pop(job_id, None)
        try:
            if self.config.skip_motion:
                self._dry_run(job, record, instruction)
                return
            sketch = self._sketch(job_id, record)
            result = job.pipeline.run(sketch, job_id=job_id, on_event=self._on_job_event, instruction=instruction)
            if self._stop.is_set() and result.state != "succeeded":
                return  # shutdown() records the job as interrupted
            final = JobEvent(job_id, result.state, reason=result.reason, progress=1.0 if result.success else 0.0,
                             timings=dict(result.timings))
            self._record(final, result.plan.to_dict() if result.plan else None,
                         {"timings_ms": {k: round(v, 1) for k, v in result.timings.items()}})
        except ApiError as e:
            self._record(JobEvent(job_id, "failed", reason=f"{e.code}: {e.message}"))
        except Exception as e:  # the job fails, the daemon lives on
            log.exception("job %s failed with an internal error", job_id)
            self._record(JobEvent(job_id, "failed", reason=f"internal: {type(e).__name__}: {e}"))
        finally:
            with self._lock:
                self._jobs.pop(job_id, None)
            self._queue.finish(job_id)
            self._work.set()
            self._prune()
            self.journal.checkpoint()  # here, off the submit path, while the log is short
            self._status()

    def _status(self) -> None:
        """The line ``systemctl status rovid`` shows."""
        busy = self._queue.running()
        running = ", ".join(f"{arm}: {job}" for arm, job in sorted(busy.items())) or "idle"
        notify(f"STATUS=cell {self.cell.name}: {len(self.cell.arms)} arm(s), {len(self.cell.cameras)} camera(s); "
               f"{running}; {len(self._queue)} queued")

    def _prune(self) -> None:
        dropped = self.journal.prune_payloads(self.config.keep_payloads)
        if dropped:
            log.info("journal: dropped the sketches of %d old job(s), keeping the newest %d", dropped, self.config.keep_payloads)

    def _on_job_event(self, event: JobEvent) -> None:
        if event.state in ("succeeded", "failed", "cancelled"):
            return  # the job thread records the final state once, with the plan
        self._record(event)

    def _dry_run(self, job: _Job, record: JobRecord, instruction: Instruction | None) -> None:
        """Plan without moving: the sketch (a blank image for strokes) stands in for the camera view;
        it is decoded again only when the planner looks at images or the job was not parsed at submit."""
        t = time.perf_counter()
        self._record(JobEvent(job.job_id, "planning"))
        planner = job.pipeline.planner
        sketch = self._sketch(job.job_id, record) if instruction is None or not isinstance(planner, SymbolicPlanner) else None
        if instruction is None:
            instruction = extract(sketch)
        image = sketch[..., :3] if isinstance(sketch, np.ndarray) else np.zeros((instruction.height, instruction.width, 3), np.uint8)
        try:
            plan = planner.plan(image, image, instruction)
        except (PlanError, ProgramError) as e:
            self._record(JobEvent(job.job_id, "failed", reason=f"plan: {e}"))
            return
        timings = {"plan": (time.perf_counter() - t) * 1000}
        self._record(JobEvent(job.job_id, "succeeded", progress=1.0, reason="motion skipped (dry run)", timings=timings),
                     plan.to_dict())

    # -- telemetry --------------------------------------------------------------------------------
    def _telemetry(self) -> None:
        """Every arm's state at ``state_hz``, on absolute deadlines."""
        period, k, t0 = 1.0 / self.config.state_hz, 0, time.monotonic()
        while not self._stop.is_set():
            k += 1
            for name, arm in self.cell.arms.items():
                try:
                    self._publish(f"{self.prefix}/arms/{name}/state", json.dumps(_state_json(arm.read_state())).encode())
                except DriverError as e:
                    log.warning("arm %s state: %s", name, e)
            self._stop.wait(max(0.0, t0 + k * period - time.monotonic()))

    def _preview_loop(self) -> None:
        """JPEG previews at ``preview_hz``, during jobs too, on a thread of their own so a slow
        frame never delays the arm states."""
        period, k, t0 = 1.0 / self.config.preview_hz, 0, time.monotonic()
        while not self._stop.wait(max(0.0, t0 + k * period - time.monotonic())):
            k = max(k + 1, int((time.monotonic() - t0) / period))  # skip ticks a slow camera missed
            self._previews()

    def _previews(self) -> None:
        for name, cam in self.cell.cameras.items():
            try:
                frame = cam.read(timeout=1.0)
            except DriverError as e:
                log.warning("camera %s preview: %s", name, e)
                continue
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 70])
            if ok:
                self._publish(f"{self.prefix}/cameras/{name}/preview", jpeg.tobytes(), zenoh.Encoding.IMAGE_JPEG)


def _state_json(s: Any) -> dict[str, Any]:
    return {"time": s.timestamp, "q": [round(float(v), 5) for v in s.q], "dq": [round(float(v), 5) for v in s.dq],
            "tcp": {"xyz": [round(float(v), 5) for v in s.tcp_pose[:3, 3]],
                    "quat_xyzw": [round(float(v), 6) for v in matrix_to_quat(s.tcp_pose[:3, :3])]},
            "gripper_opening": round(float(s.gripper_opening), 5), "fault_code": s.fault_code,
            "fault_message": s.fault_message, "accepts_motion": s.accepts_motion}


def _vlm_config(section: dict[str, Any], source: str) -> VlmConfig:
    """The ``[vlm]`` section of the cell config: ``VlmConfig``'s fields."""
    from drivers.config import DeviceSpec, build_device_config
    from drivers.errors import ConfigError

    try:
        return build_device_config(VlmConfig, DeviceSpec("section", "vlm", "vlm", section), source)
    except ConfigError:
        raise
    except ValueError as e:  # VlmConfig's own checks
        raise ConfigError(f"{source} [vlm]: {e}") from e


def run_daemon(config: DaemonConfig) -> int:
    daemon = Daemon(config)
    daemon.install_signal_handlers()  # before start(): a SIGTERM while arms activate still stops cleanly
    try:
        daemon.start()
    except Exception:
        daemon.journal.close()
        raise
    daemon.serve()
    return 0
