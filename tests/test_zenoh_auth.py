"""Zenoh authentication on the daemon: user-password over tcp, and the shipped secure config
(mutual TLS + usrpwd + access control) rewritten for loopback.

What zenoh 1.x really does to a client without credentials, in peer mode: its session opens
(peers do not fail on a refused connect) but the daemon closes the link during the handshake,
so the client never learns of the daemon's queryables and its queries end at once with no
reply. The tests assert exactly that, with a bounded timeout.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from daemon_harness import DaemonProcess
from rovid.bench_api import bench_sketches
from rovid.client import NoAnswer
from rovid.zenoh_config import zenoh_config

REPO = Path(__file__).resolve().parents[1]
SECURE_EXAMPLE = REPO / "configs" / "zenoh-secure.json5"
NO_REPLY_WITHIN = 3.0  # s: how long a refused client waits for an answer it must not get


@pytest.fixture(scope="module")
def sketch() -> bytes:
    return bench_sketches(1)[0]


def client(endpoint: str, user: str | None = None, password: str | None = None, tls: dict[str, str] | None = None) -> zenoh.Config:
    """A tablet's session config: peer, connect to ``endpoint``, multicast off, these credentials."""
    conf = zenoh_config(connect=[endpoint])
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    for key, value in (tls or {}).items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return conf


def submit_replies(conf: zenoh.Config, sketch: bytes, key: str = "rovi/sim/jobs/submit") -> tuple[list[dict], float]:
    """Open a session, submit once, close; (JSON replies, seconds the query took)."""
    with zenoh.open(conf) as session:
        t = time.monotonic()
        replies = [json.loads(r.ok.payload.to_bytes()) for r in session.get(
            key, payload=sketch, encoding=zenoh.Encoding.IMAGE_PNG, attachment=json.dumps({"camera": "top"}),
            timeout=NO_REPLY_WITHIN) if r.ok is not None]
        return replies, time.monotonic() - t


def test_usrpwd_lets_the_right_user_submit_and_no_one_else(tmp_path: Path, sketch: bytes) -> None:
    users = tmp_path / "users.txt"
    users.write_text("tablet-1:correct-horse-battery\noperator:staple-42\n")
    config = tmp_path / "zenoh.json5"
    config.write_text(json.dumps({"mode": "peer", "scouting": {"multicast": {"enabled": False}},
                                  "transport": {"auth": {"usrpwd": {"dictionary_file": str(users)}}}}))
    d = DaemonProcess(tmp_path, "--skip-motion", "--zenoh-config", str(config),
                      client_config=lambda ep: client(ep, "tablet-1", "correct-horse-battery"))
    d.start()
    try:
        job = d.submit(sketch)
        assert job["state"] == "queued", job
        assert d.wait_state(job["job_id"], ("succeeded",), timeout=60)["state"] == "succeeded"
        for who, conf in {"no credentials": client(d.endpoint),
                          "wrong password": client(d.endpoint, "tablet-1", "guess"),
                          "unknown user": client(d.endpoint, "mallory", "correct-horse-battery")}.items():
            replies, took = submit_replies(conf, sketch)
            assert replies == [], f"{who}: the daemon must not answer"
            assert took <= NO_REPLY_WITHIN + 1.0, f"{who}: the query ends by its timeout"
        listed = d.json("jobs")["jobs"]
        assert [j["job_id"] for j in listed] == [job["job_id"]], "only the authenticated submit became a job"
        assert d.proc.poll() is None
    finally:
        d.stop()


# -- the shipped secure example: mutual TLS + usrpwd + access control --------------------------------

OPENSSL = shutil.which("openssl")


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run([OPENSSL, *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_pki(folder: Path, names: tuple[str, ...]) -> None:
    """A CA (ca.pem) and for each name a certificate <name>.pem / <name>.key it signed
    (SAN 127.0.0.1 and localhost, usable as server and client)."""
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl("req", "-x509", *ec, "-days", "2", "-subj", "/CN=rovid test CA", "-keyout", "ca.key", "-out", "ca.pem", cwd=folder)
    (folder / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                                    "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    for name in names:
        _openssl("req", *ec, "-subj", f"/CN={name}", "-keyout", f"{name}.key", "-out", f"{name}.csr", cwd=folder)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-days", "2",
                 "-extfile", "ext.cnf", "-out", f"{name}.pem", cwd=folder)


def secure_example_for(folder: Path) -> Path:
    """configs/zenoh-secure.json5 with its paths, cell name and listen address made local."""
    text = SECURE_EXAMPLE.read_text()
    for old, new in (("/etc/rovid/tls/ca.pem", folder / "ca.pem"), ("/etc/rovid/tls/rovid.pem", folder / "daemon.pem"),
                     ("/etc/rovid/tls/rovid.key", folder / "daemon.key"), ("/etc/rovid/zenoh-users.txt", folder / "users.txt"),
                     ("rovi/lab/", "rovi/sim/")):
        assert str(old) in text, f"the example no longer mentions {old}"
        text = text.replace(str(old), str(new))
    path = folder / "zenoh-secure.json5"
    path.write_text(text)
    return path


def test_the_secure_example_is_valid_zenoh_config() -> None:
    conf = zenoh.Config.from_file(str(SECURE_EXAMPLE))  # zenoh refuses unknown keys and values
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"
    assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


@pytest.mark.skipif(OPENSSL is None, reason="openssl is not installed: cannot make test certificates")
def test_secure_example_mtls_usrpwd_and_acl(tmp_path: Path, sketch: bytes) -> None:
    make_pki(tmp_path, ("daemon", "tablet-1", "operator", "stranger"))
    (tmp_path / "users.txt").write_text("tablet-1:t1-secret\noperator:op-secret\n")
    config = secure_example_for(tmp_path)

    def tls(cert: str | None) -> dict[str, str]:
        out = {"root_ca_certificate": str(tmp_path / "ca.pem")}
        if cert:
            out.update(enable_mtls=True, connect_certificate=str(tmp_path / f"{cert}.pem"),
                       connect_private_key=str(tmp_path / f"{cert}.key"))
        return out

    d = DaemonProcess(tmp_path, "--skip-motion", "--zenoh-config", str(config), protocol="tls",
                      client_config=lambda ep: client(ep, "tablet-1", "t1-secret", tls("tablet-1")))
    d.start()
    try:
        job = d.submit(sketch)
        assert job["state"] == "queued", job
        events: list[dict] = []
        d.session.declare_subscriber("rovi/sim/jobs/*/events", lambda s: events.append(json.loads(s.payload.to_bytes())))
        assert d.wait_state(job["job_id"], ("succeeded",), timeout=60)["state"] == "succeeded"
        assert d.json("estop") == {"estop": True}, "tablets may press the e-stop"
        with pytest.raises(NoAnswer):
            d.query("estop/release", timeout=NO_REPLY_WITHIN)  # ...but only operators may release it
        operator = client(d.endpoint, "operator", "op-secret", tls("operator"))
        with zenoh.open(operator) as s:
            released = [json.loads(r.ok.payload.to_bytes()) for r in s.get("rovi/sim/estop/release", timeout=10.0) if r.ok]
        assert released == [{"estop": False}]
        second = d.submit(sketch)
        assert second["state"] == "queued"
        d.wait_state(second["job_id"], ("succeeded",), timeout=60)
        time.sleep(0.3)
        assert {"queued", "planning", "succeeded"} <= {e["state"] for e in events if e["job_id"] == second["job_id"]}, \
            "tablets receive job events through the ACL"
        tcp_endpoint = d.endpoint.replace("tls/", "tcp/")
        for who, conf in {"no client certificate": client(d.endpoint, "tablet-1", "t1-secret", tls(None)),
                          "certificate, no password": client(d.endpoint, tls=tls("stranger")),
                          "certificate, wrong password": client(d.endpoint, "tablet-1", "guess", tls("tablet-1")),
                          "plain tcp": client(tcp_endpoint, "tablet-1", "t1-secret")}.items():
            replies, took = submit_replies(conf, sketch)
            assert replies == [], f"{who}: the daemon must not answer"
            assert took <= NO_REPLY_WITHIN + 1.0
        assert len(d.json("jobs")["jobs"]) == 2
    finally:
        d.stop()
