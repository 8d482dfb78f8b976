"""rovid.journal on a real SQLite file and payload folder: records, FIFO queue, recovery,
migrations from versions 1 and 2, retention, damaged payloads, a bounded write-ahead log."""

from __future__ import annotations

import hashlib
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


@pytest.mark.parametrize("version", [1, 2])
def test_an_older_journal_is_migrated_with_its_payloads(tmp_path: Path, version: int) -> None:
    path, old = tmp_path / f"v{version}.sqlite", b"\x89PNG old"
    with sqlite3.connect(path) as db:
        db.executescript(V1_SCHEMA)
        db.execute("INSERT INTO jobs (job_id, client, camera, options, encoding, payload, payload_sha256, state, created, updated) "
                   "VALUES ('old', 'tablet', 'top', ?, 'image/png', ?, ?, 'queued', 1.0, 1.0)",
                   (json.dumps({}), old, hashlib.sha256(old).hexdigest()))
        if version == 2:
            db.executescript("CREATE TABLE payloads (job_id TEXT PRIMARY KEY, payload BLOB NOT NULL);"
                             "INSERT INTO payloads SELECT job_id, payload FROM jobs; ALTER TABLE jobs DROP COLUMN payload;"
                             "PRAGMA user_version=2;")
    j = Journal(path)
    assert j.queued() == ["old"] and j.payload("old") == b"\x89PNG old"
    new, _ = submit(j, b"new")
    assert j.payload(new.job_id) == b"new"
    j.close()
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert "payload" not in [r[1] for r in db.execute("PRAGMA table_info(jobs)")]
        assert "payloads" not in {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}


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
    assert j.queued() == [] and j.jobs() == [], "the job row and its events were rolled back together"
    assert list(j.payload_dir.iterdir()) == [], "and its payload file went with them"
    j.close()


def test_orphan_and_damaged_payload_files(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    job, _ = submit(j, b"sketch bytes")
    (j.payload_dir / "0123456789abcdef").write_bytes(b"a file whose job never committed")
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    assert [f.name for f in j.payload_dir.iterdir()] == [job.job_id], "orphans are dropped on open"
    (j.payload_dir / job.job_id).write_bytes(b"sketch byt")  # truncated by a power cut
    with pytest.raises(ValueError, match="damaged"):
        j.payload(job.job_id)
    with pytest.raises(KeyError, match="no sketch"):
        j.payload("unknown")
    j.close()


def test_checkpoints_between_submits_keep_the_write_ahead_log_small(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j.sqlite")
    for i in range(200):
        job, _ = submit(j, bytes(400_000))  # a camera-sized sketch each
        j.update(job.job_id, {"job_id": job.job_id, "state": "succeeded"})
        if i % 20 == 0:
            j.checkpoint()
    wal = tmp_path / "j.sqlite-wal"
    assert wal.stat().st_size < 4_000_000, f"the WAL grew to {wal.stat().st_size / 1e6:.1f} MB"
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
