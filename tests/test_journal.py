"""rovid.journal on a real SQLite file: records, FIFO queue, recovery, the v1 -> v2 migration."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from rovid.journal import SCHEMA_VERSION, Journal

V1_SCHEMA = """
CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, job_id TEXT UNIQUE NOT NULL, request_id TEXT UNIQUE,
    client TEXT NOT NULL, camera TEXT NOT NULL, options TEXT NOT NULL, encoding TEXT NOT NULL, payload BLOB NOT NULL,
    payload_sha256 TEXT NOT NULL, state TEXT NOT NULL, reason TEXT NOT NULL DEFAULT '', plan TEXT, result TEXT,
    created REAL NOT NULL, updated REAL NOT NULL);
CREATE TABLE events (id INTEGER PRIMARY KEY AUTOINCREMENT, job_id TEXT NOT NULL REFERENCES jobs(job_id),
    time REAL NOT NULL, event TEXT NOT NULL);
"""


def submit(j: Journal, payload: bytes = b"png", request_id: str | None = None):
    return j.submit(payload, "image/png", "top", {"camera": "top"}, "tablet", request_id)


def test_jobs_queue_fifo_and_request_ids_are_idempotent(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    a, created_a = submit(j, b"one", "r1")
    again, created_again = submit(j, b"one", "r1")
    b, _ = submit(j, b"two")
    assert created_a and not created_again and again.job_id == a.job_id
    assert j.queued() == [a.job_id, b.job_id]
    assert j.payload(b.job_id) == b"two" and a.state == "queued"
    j.update(a.job_id, {"job_id": a.job_id, "state": "succeeded", "time": 1.0}, plan={"task": "t"}, result={"ok": 1})
    assert j.queued() == [b.job_id]
    record = j.get(a.job_id)
    assert record is not None and (record.state, record.plan, record.result) == ("succeeded", {"task": "t"}, {"ok": 1})
    assert [e["state"] for e in j.events(a.job_id)] == ["queued", "succeeded"]
    j.close()


def test_recover_interrupts_running_jobs_and_keeps_queued_ones(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    running, _ = submit(j)
    queued, _ = submit(j)
    j.update(running.job_id, {"job_id": running.job_id, "state": "executing"})
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    assert j.recover() == [running.job_id]
    assert j.get(running.job_id).state == "interrupted" and j.queued() == [queued.job_id]
    j.close()


def test_the_queue_reads_an_index_not_the_payloads(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    j.close()
    with sqlite3.connect(tmp_path / "j.sqlite") as db:
        plan = " ".join(str(r[-1]) for r in db.execute("EXPLAIN QUERY PLAN SELECT job_id FROM jobs WHERE state='queued' ORDER BY seq"))
        columns = [r[1] for r in db.execute("PRAGMA table_info(jobs)")]
    assert "jobs_by_state" in plan and "payload" not in columns


def test_a_version_1_journal_is_migrated_with_its_payloads(tmp_path: Path) -> None:
    path = tmp_path / "v1.sqlite"
    with sqlite3.connect(path) as db:
        db.executescript(V1_SCHEMA)
        db.execute("INSERT INTO jobs (job_id, client, camera, options, encoding, payload, payload_sha256, state, created, updated) "
                   "VALUES ('old', 'tablet', 'top', ?, 'image/png', ?, 'sha', 'queued', 1.0, 1.0)", (json.dumps({}), b"\x89PNG old"))
    j = Journal(path)
    assert j.queued() == ["old"] and j.payload("old") == b"\x89PNG old"
    new, _ = submit(j, b"new")
    assert j.payload(new.job_id) == b"new"
    j.close()
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert "payload" not in [r[1] for r in db.execute("PRAGMA table_info(jobs)")]


def test_a_submit_that_fails_half_way_leaves_nothing_behind(tmp_path: Path, monkeypatch) -> None:
    j = Journal(tmp_path / "j.sqlite")

    def broken_event(*_args) -> None:
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(j, "_event", broken_event)
    try:
        submit(j, b"lost")
    except sqlite3.OperationalError:
        pass
    monkeypatch.undo()
    assert j.queued() == [] and j.jobs() == [], "the job row and its payload were rolled back together"
    j.close()


def test_pruning_drops_old_finished_payloads_only(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    ids = [submit(j, f"p{i}".encode())[0].job_id for i in range(5)]
    for job_id in ids[:4]:
        j.update(job_id, {"job_id": job_id, "state": "succeeded"})
    assert j.prune_payloads(keep=2) == 2
    assert [j.payload(i) for i in ids[2:]] == [b"p2", b"p3", b"p4"], "the newest finished and the queued job keep theirs"
    for old in ids[:2]:
        with pytest.raises(KeyError):
            j.payload(old)
        assert j.get(old).payload_sha256 and [e["state"] for e in j.events(old)] == ["queued", "succeeded"]
    assert j.prune_payloads(keep=2) == 0
    j.close()
