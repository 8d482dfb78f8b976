"""The job journal: every job, its payload, plan, events and outcome, in one SQLite file.

Writes are committed before the daemon acknowledges anything (WAL, synchronous=NORMAL:
durable across a crash or SIGKILL of the process; a power cut may lose the last commits),
so a job acknowledged as queued survives a SIGKILL. On start-up, a job that was planning or
executing becomes ``interrupted`` (never resumed on its own); queued jobs stay queued.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

SCHEMA_VERSION = 2  # PRAGMA user_version; 1 kept payloads inside ``jobs`` (see ``_migrate_v1``)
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
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    plan TEXT,
    result TEXT,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS payloads (
    job_id TEXT PRIMARY KEY REFERENCES jobs(job_id),
    payload BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT NOT NULL REFERENCES jobs(job_id),
    time REAL NOT NULL,
    event TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_by_job ON events(job_id, id);
CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs(state, seq);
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
    """Thread-safe access to the journal file."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            if self._db.execute("PRAGMA user_version").fetchone()[0] < 2 and self._has_inline_payloads():
                self._migrate_v1()
            self._db.executescript(SCHEMA)
            self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def _has_inline_payloads(self) -> bool:
        return any(r[1] == "payload" for r in self._db.execute("PRAGMA table_info(jobs)"))

    def _migrate_v1(self) -> None:
        """Move version 1's payloads out of ``jobs``: every scan of ``jobs`` (the queue, the job
        list) walked each row's megabyte of payload pages to reach the columns after it."""
        with self._transaction():
            self._db.execute("CREATE TABLE payloads (job_id TEXT PRIMARY KEY REFERENCES jobs(job_id), payload BLOB NOT NULL)")
            self._db.execute("INSERT INTO payloads (job_id, payload) SELECT job_id, payload FROM jobs")
            self._db.execute("ALTER TABLE jobs DROP COLUMN payload")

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
        with self._lock, self._transaction():
            if request_id:
                row = self._db.execute("SELECT job_id FROM jobs WHERE request_id=?", (request_id,)).fetchone()
                if row:
                    return self._get(row[0]), False
            job_id = uuid.uuid4().hex[:16]
            now = time.time()
            self._db.execute(
                "INSERT INTO jobs (job_id, request_id, client, camera, options, encoding, payload_sha256, state, "
                "created, updated) VALUES (?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?)",
                (job_id, request_id or None, client, camera, json.dumps(options), encoding,
                 hashlib.sha256(payload).hexdigest(), now, now))
            self._db.execute("INSERT INTO payloads (job_id, payload) VALUES (?, ?)", (job_id, payload))
            self._event(job_id, {"job_id": job_id, "state": "queued", "time": now})
            return self._get(job_id), True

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
        """The sketch as submitted; KeyError once ``prune_payloads`` dropped it."""
        with self._lock:
            row = self._db.execute("SELECT payload FROM payloads WHERE job_id=?", (job_id,)).fetchone()
        if row is None:
            raise KeyError(job_id)
        return bytes(row[0])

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
            cursor = self._db.execute(
                f"DELETE FROM payloads WHERE job_id IN (SELECT job_id FROM jobs WHERE state IN {FINAL} "
                "ORDER BY seq DESC LIMIT -1 OFFSET ?)", (keep,))
            return cursor.rowcount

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
