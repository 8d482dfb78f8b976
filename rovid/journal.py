"""The job journal: every job, its payload hash, plan, events and outcome in one SQLite file,
and each job's sketch in a file beside it.

Writes are committed before the daemon acknowledges anything (WAL, synchronous=NORMAL:
durable across a crash or SIGKILL of the process; a power cut may lose the last commits),
so a job acknowledged as queued survives a SIGKILL. On start-up, a job that was planning or
executing becomes ``interrupted`` (never resumed on its own); queued jobs stay queued.

Sketches live in ``<journal>.payloads/<job_id>`` (written, then renamed into place, before
the job's row commits; checked against the row's SHA-256 when read), not in the database:
as blobs they made every WAL checkpoint copy megabytes, a ~20 ms stall inside every few
submits' commit.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

log = logging.getLogger(__name__)

SCHEMA_VERSION = 3  # PRAGMA user_version; 1 kept payloads in ``jobs``, 2 in a ``payloads`` table (see _migrate)
SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT UNIQUE NOT NULL,
    request_id TEXT UNIQUE,
    client TEXT NOT NULL,
    camera TEXT NOT NULL,
    options TEXT NOT NULL,
    encoding TEXT NOT NULL,
    payload_sha256 TEXT NOT NULL,
    payload_kept INTEGER NOT NULL DEFAULT 1,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    plan TEXT,
    result TEXT,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT NOT NULL REFERENCES jobs(job_id),
    time REAL NOT NULL,
    event TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_by_job ON events(job_id, id);
CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs(state, seq);
CREATE INDEX IF NOT EXISTS jobs_with_payload ON jobs(payload_kept, seq);
"""
ACTIVE = ("planning", "executing")
FINAL = ("succeeded", "failed", "cancelled", "interrupted")


@dataclass(frozen=True)
class JobRecord:
    """A job as the journal has it (times [s, Unix])."""

    job_id: str
    request_id: str | None
    client: str
    camera: str
    options: dict[str, Any]
    encoding: str
    payload_sha256: str
    state: str
    reason: str
    plan: dict[str, Any] | None
    result: dict[str, Any] | None
    created: float
    updated: float

    def to_dict(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "request_id": self.request_id, "client": self.client, "camera": self.camera,
                "options": self.options, "encoding": self.encoding, "payload_sha256": self.payload_sha256,
                "state": self.state, "reason": self.reason, "plan": self.plan, "result": self.result,
                "created": self.created, "updated": self.updated}


class Journal:
    """Thread-safe access to the journal file and its payload folder."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.payload_dir = self.path.with_name(self.path.name + ".payloads")
        self.payload_dir.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._migrate()
            self._db.executescript(SCHEMA)
            self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            self._drop_orphan_payloads()
        self._checkpointer = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
        self._checkpoint_lock = threading.Lock()

    def checkpoint(self) -> None:
        """Copy committed pages from the write-ahead log into the database file between
        submits (SQLite also does it inside a commit once the log reaches 1000 pages). The
        daemon calls this from its main thread, on a connection of its own; PASSIVE never
        waits for, or blocks, the writer."""
        with self._checkpoint_lock:
            self._checkpointer.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()  # fetched: no read stays open

    def _migrate(self) -> None:
        """Versions 1 and 2 kept payloads in the database (1 inside ``jobs``, where every scan of
        the queue walked each row's payload pages; 2 in a ``payloads`` table): write them to
        files and drop them."""
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "jobs" not in tables:
            return
        columns = {r[1] for r in self._db.execute("PRAGMA table_info(jobs)")}
        source = "jobs" if "payload" in columns else "payloads" if "payloads" in tables else None
        if source is None:
            return
        rows = self._db.execute(f"SELECT job_id, payload FROM {source}").fetchall()
        for job_id, payload in rows:
            self._write_payload(job_id, bytes(payload))
        with self._transaction():
            if source == "jobs":
                self._db.execute("ALTER TABLE jobs DROP COLUMN payload")
            else:
                self._db.execute("DROP TABLE payloads")
            if "payload_kept" not in columns:
                self._db.execute("ALTER TABLE jobs ADD COLUMN payload_kept INTEGER NOT NULL DEFAULT 1")
        log.info("journal %s: moved %d payload(s) to %s (schema %d)", self.path, len(rows), self.payload_dir, SCHEMA_VERSION)

    def _drop_orphan_payloads(self) -> None:
        """Payload files without a committed job (the daemon died between the file and the row)."""
        kept = {r[0] for r in self._db.execute("SELECT job_id FROM jobs WHERE payload_kept=1")}
        for f in self.payload_dir.iterdir():
            if f.name not in kept:
                f.unlink(missing_ok=True)

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        """One atomic commit (the connection is in autocommit mode: each statement alone would
        be its own transaction)."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def close(self) -> None:
        with self._checkpoint_lock:
            self._checkpointer.close()
        with self._lock:
            self._db.close()

    def recover(self) -> list[str]:
        """Mark jobs that were running when the daemon died as interrupted; returns their ids."""
        now = time.time()
        with self._lock, self._transaction():
            ids = [r[0] for r in self._db.execute(f"SELECT job_id FROM jobs WHERE state IN {ACTIVE}")]
            for job_id in ids:
                self._db.execute("UPDATE jobs SET state='interrupted', reason=?, updated=? WHERE job_id=?",
                                 ("the daemon stopped while the job ran; resubmit it to run it again", now, job_id))
                self._event(job_id, {"job_id": job_id, "state": "interrupted", "reason": "daemon restarted", "time": now})
        return ids

    def submit(self, payload: bytes, encoding: str, camera: str, options: dict[str, Any], client: str,
               request_id: str | None) -> tuple[JobRecord, bool]:
        """Add a queued job, or return the one with this ``request_id``; (record, created)."""
        with self._lock:
            if request_id:
                row = self._db.execute("SELECT job_id FROM jobs WHERE request_id=?", (request_id,)).fetchone()
                if row:
                    return self._get(row[0]), False
            job_id = uuid.uuid4().hex[:16]
            now = time.time()
            self._write_payload(job_id, payload)  # first: a committed job always has its sketch
            try:
                with self._transaction():
                    self._db.execute(
                        "INSERT INTO jobs (job_id, request_id, client, camera, options, encoding, payload_sha256, state, "
                        "created, updated) VALUES (?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?)",
                        (job_id, request_id or None, client, camera, json.dumps(options), encoding,
                         hashlib.sha256(payload).hexdigest(), now, now))
                    self._event(job_id, {"job_id": job_id, "state": "queued", "time": now})
            except BaseException:
                (self.payload_dir / job_id).unlink(missing_ok=True)
                raise
            return self._get(job_id), True

    def _write_payload(self, job_id: str, payload: bytes) -> None:
        tmp = self.payload_dir / f".{job_id}.tmp"
        tmp.write_bytes(payload)
        os.replace(tmp, self.payload_dir / job_id)  # whole or absent, never half a file

    def update(self, job_id: str, event: dict[str, Any], plan: dict[str, Any] | None = None,
               result: dict[str, Any] | None = None) -> None:
        """Record an event and the job's new state (and its plan / result when given)."""
        with self._lock, self._transaction():
            self._db.execute("UPDATE jobs SET state=?, reason=?, updated=?, plan=COALESCE(?, plan), result=COALESCE(?, result) "
                             "WHERE job_id=?", (event["state"], event.get("reason", ""), event.get("time", time.time()),
                                                None if plan is None else json.dumps(plan),
                                                None if result is None else json.dumps(result), job_id))
            self._event(job_id, event)

    def get(self, job_id: str) -> JobRecord | None:
        with self._lock:
            return self._get(job_id)

    def payload(self, job_id: str) -> bytes:
        """The sketch as submitted. ``KeyError`` for an unknown job or one whose sketch
        ``prune_payloads`` dropped, or was lost; ``ValueError`` when the file's SHA-256 is not
        the one recorded at submit (a power cut between write and disk)."""
        record = self.get(job_id)
        path = self.payload_dir / job_id
        if record is None or not path.is_file():
            raise KeyError(f"the journal holds no sketch for job {job_id}")
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != record.payload_sha256:
            raise ValueError(f"the sketch file of job {job_id} is damaged (its SHA-256 differs from the journal's)")
        return data

    def events(self, job_id: str) -> list[dict[str, Any]]:
        with self._lock:
            return [json.loads(r[0]) for r in self._db.execute("SELECT event FROM events WHERE job_id=? ORDER BY id", (job_id,))]

    def jobs(self, limit: int = 100) -> list[JobRecord]:
        """The newest ``limit`` jobs, newest first."""
        with self._lock:
            ids = [r[0] for r in self._db.execute("SELECT job_id FROM jobs ORDER BY seq DESC LIMIT ?", (limit,))]
            return [r for r in (self._get(i) for i in ids) if r is not None]

    def queued(self) -> list[str]:
        """Queued job ids, oldest first (FIFO)."""
        with self._lock:
            return [r[0] for r in self._db.execute("SELECT job_id FROM jobs WHERE state='queued' ORDER BY seq")]

    def prune_payloads(self, keep: int) -> int:
        """Delete the payloads of all but the newest ``keep`` finished jobs (their records, hashes,
        plans and events stay; queued and running jobs keep theirs); returns how many went."""
        with self._lock, self._transaction():
            row = self._db.execute(f"SELECT seq FROM jobs WHERE state IN {FINAL} ORDER BY seq DESC LIMIT 1 OFFSET ?",
                                   (keep,)).fetchone()  # the newest finished job that loses its sketch
            ids = [] if row is None else [r[0] for r in self._db.execute(
                f"SELECT job_id FROM jobs WHERE payload_kept=1 AND seq <= ? AND state IN {FINAL}", (row[0],))]
            self._db.executemany("UPDATE jobs SET payload_kept=0 WHERE job_id=?", [(i,) for i in ids])
        for job_id in ids:
            (self.payload_dir / job_id).unlink(missing_ok=True)
        return len(ids)

    def _event(self, job_id: str, event: dict[str, Any]) -> None:
        self._db.execute("INSERT INTO events (job_id, time, event) VALUES (?, ?, ?)",
                         (job_id, event.get("time", time.time()), json.dumps(event)))

    def _get(self, job_id: str) -> JobRecord | None:
        row = self._db.execute(
            "SELECT job_id, request_id, client, camera, options, encoding, payload_sha256, state, reason, plan, result, "
            "created, updated FROM jobs WHERE job_id=?", (job_id,)).fetchone()
        if row is None:
            return None
        return JobRecord(row[0], row[1], row[2], row[3], json.loads(row[4]), row[5], row[6], row[7], row[8],
                         None if row[9] is None else json.loads(row[9]), None if row[10] is None else json.loads(row[10]),
                         row[11], row[12])
