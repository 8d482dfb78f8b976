"""Fuzzing the tablet API's decoders with hypothesis, in-process and against the running daemon.

The property: ``decode_sketch`` / ``parse_options`` return a value or raise ``ApiError``;
``parse_program`` returns calls or raises ``ProgramError``; nothing else escapes and nothing
hangs (hypothesis deadlines per example, pytest-timeout per test). Needs ``hypothesis``.
"""

from __future__ import annotations

import json
import random
import struct
import time
import zlib
from datetime import timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="fuzzing needs hypothesis (pip install hypothesis)")
from hypothesis import HealthCheck, event, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from drivers.camera import Intrinsics  # noqa: E402
from rovid.api import MAX_PAYLOAD, ApiError, SubmitOptions, decode_sketch, parse_options, raster_size  # noqa: E402
from rovid.program import ProgramCall, ProgramError, keypoint_variables, parse_program  # noqa: E402
from rovid.skills import SKILLS  # noqa: E402

FUZZ = settings(max_examples=200, deadline=timedelta(seconds=2), database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
CAMERA = Intrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)
API_CODES = {"payload_too_large", "empty_payload", "bad_encoding", "undecodable_image", "image_size_mismatch",
             "bad_vector_sketch", "missing_attachment", "bad_attachment", "unknown_camera"}
ENCODINGS = st.one_of(st.sampled_from(["image/png", "image/jpeg", "application/json", "text/plain", "", "image/png;q=1",
                                       "application/json;charset=utf-16", "image/webp", "image/tiff"]), st.text(max_size=20))


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bomb(width: int, height: int) -> bytes:
    """A valid PNG header for a width x height RGB image whose first rows are zeros (no decode needed to refuse it)."""
    ihdr = _png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
    idat = _png_chunk(b"IDAT", zlib.compress(b"\0" * min(width * 3 + 1, 1 << 16) * 4, 9))
    return b"\x89PNG\r\n\x1a\n" + ihdr + idat + _png_chunk(b"IEND", b"")


def _real(ext: str, size: tuple[int, int] = (640, 480), channels: int = 3, seed: int = 0) -> bytes:
    img = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], channels), np.uint8)
    return cv2.imencode(ext, img)[1].tobytes()


REAL_PNG, REAL_JPEG = _real(".png"), _real(".jpg")

png_like = st.builds(
    lambda w, h, depth, ctype, tail: b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, 0)) + tail,
    st.integers(0, 2**32 - 1) | st.sampled_from([640, 0, 1]), st.integers(0, 2**32 - 1) | st.sampled_from([480, 0, 1]),
    st.sampled_from([1, 2, 4, 8, 16, 0, 255]), st.sampled_from([0, 2, 3, 4, 6, 7]), st.binary(max_size=512))
jpeg_like = st.builds(
    lambda pre, w, h, tail: b"\xff\xd8" + pre + b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, h, w, 1) + b"\x01\x11\x00" + tail,
    st.sampled_from([b"", b"\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00", b"\xff\xff", b"\xff\xd0"]),
    st.integers(0, 65535) | st.just(640), st.integers(0, 65535) | st.just(480), st.binary(max_size=512))


@st.composite
def mutated_real(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from([REAL_PNG, REAL_JPEG])))
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255))
    return bytes(data[:draw(st.integers(0, len(data)))])


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
                           lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
                           max_leaves=30)
stroke = st.fixed_dictionaries({"color": st.lists(st.integers(-5, 300), min_size=0, max_size=4) | json_values,
                                "width": st.floats(-10, 50) | json_values,
                                "points": st.lists(st.lists(st.floats(-1e4, 1e4), min_size=0, max_size=4), max_size=20) | json_values})
vector_doc = st.fixed_dictionaries({"width": st.sampled_from([640, 320, 640.0, "640"]) | json_values,
                                    "height": st.sampled_from([480, 240]) | json_values,
                                    "strokes": st.lists(stroke | json_values, max_size=5) | json_values})


def _json_bytes(value: object, codec: str) -> bytes:
    return json.dumps(value).encode(codec, errors="surrogatepass") if codec != "raw" else repr(value).encode()


json_payloads = st.builds(_json_bytes, vector_doc | json_values, st.sampled_from(["utf-8", "utf-16", "utf-32", "latin-1", "raw"]))


def _check_sketch(result: object) -> None:
    event(f"accepted {type(result).__name__}")
    if isinstance(result, np.ndarray):
        assert result.dtype == np.uint8 and result.shape[:2] == (480, 640) and result.shape[2] in (3, 4)
    else:
        assert isinstance(result, dict) and (result["width"], result["height"]) == (640, 480)
        assert isinstance(result["strokes"], list)


def _check_error(e: ApiError) -> None:
    event(f"ApiError {e.code}")
    assert e.code in API_CODES, e.code
    assert e.message
    json.dumps(e.to_reply())  # every rejection is a JSON reply


RASTER = st.sampled_from(["image/png", "image/jpeg", "image/png;q=1"])
submissions = st.one_of(
    st.tuples(st.binary(max_size=4096) | png_like | jpeg_like | mutated_real() | st.sampled_from([REAL_PNG, REAL_JPEG]), RASTER),
    st.tuples(json_payloads, st.sampled_from(["application/json", "application/json;charset=utf-8"])),
    st.tuples(st.binary(max_size=512) | json_payloads | st.just(REAL_PNG), ENCODINGS),
)


@FUZZ
@given(submission=submissions, max_bytes=st.sampled_from([MAX_PAYLOAD] * 8 + [64, 0]))
@example(submission=(png_bomb(30000, 30000), "image/png"), max_bytes=MAX_PAYLOAD)
@example(submission=(b"[" * 100_000, "application/json"), max_bytes=MAX_PAYLOAD)
@example(submission=(b'{"width": 640, "height": 480, "strokes": [NaN, 1e400]}', "application/json"), max_bytes=MAX_PAYLOAD)
@example(submission=(_real(".bmp"), "image/png"), max_bytes=MAX_PAYLOAD)
@example(submission=(REAL_JPEG, "image/png"), max_bytes=MAX_PAYLOAD)
def test_decode_sketch_returns_a_sketch_or_raises_api_error(submission: tuple[bytes, str], max_bytes: int) -> None:
    payload, encoding = submission
    try:
        result = decode_sketch(payload, encoding, CAMERA, max_bytes)
    except ApiError as e:
        _check_error(e)
    else:
        _check_sketch(result)


def test_decode_sketch_refuses_a_decompression_bomb_without_decoding_it() -> None:
    bomb = png_bomb(30000, 30000)  # 2.7 GB of pixels in a few kB
    t = time.perf_counter()
    with pytest.raises(ApiError) as e:
        decode_sketch(bomb, "image/png", CAMERA)
    assert e.value.code == "image_size_mismatch" and time.perf_counter() - t < 0.1
    assert raster_size(bomb) == (30000, 30000)
    assert raster_size(REAL_PNG) == raster_size(REAL_JPEG) == (640, 480)
    assert decode_sketch(_real(".png", channels=4), "image/png", CAMERA).shape == (480, 640, 4)


valid_attachment = st.builds(lambda d: json.dumps(d).encode(), st.fixed_dictionaries(
    {"camera": st.sampled_from(["top", "side"])},
    optional={"style": st.sampled_from(["geometric", "loose", None]), "arm": st.sampled_from(["xarm6", None]),
              "planner": st.sampled_from(["symbolic", "vlm", None]), "request_id": st.text(min_size=1, max_size=128),
              "client": st.text(min_size=0, max_size=64)}))
attachments = st.one_of(
    valid_attachment, st.none(), st.binary(max_size=256), st.builds(_json_bytes, json_values, st.sampled_from(["utf-8", "utf-16", "raw"])),
    st.builds(lambda d: json.dumps(d).encode(), st.fixed_dictionaries(
        {"camera": st.sampled_from(["top", "side", "back", ""]) | json_values},
        optional={k: st.sampled_from(v) | json_values for k, v in {
            "style": ["geometric", "loose", None, "sloppy"], "arm": ["xarm6", None, "ur5"], "planner": ["symbolic", "vlm", None, "gpt"],
            "request_id": ["r-1", "", "x" * 129], "client": ["tablet", "", "y" * 65], "colour": ["red"]}.items()})))


@FUZZ
@given(attachment=attachments, cameras=st.sampled_from([["top", "side"]] * 4 + [[]]) | st.lists(st.text(max_size=6), max_size=3),
       arms=st.sampled_from([["xarm6"], ["xarm6", "ur5"], []]) | st.lists(st.text(max_size=6), max_size=3))
@example(attachment=b'{"camera": ' * 50_000, cameras=["top"], arms=[])
def test_parse_options_returns_options_or_raises_api_error(attachment, cameras: list[str], arms: list[str]) -> None:
    try:
        options = parse_options(attachment, cameras, arms)
    except ApiError as e:
        _check_error(e)
    else:
        event("accepted")
        assert isinstance(options, SubmitOptions) and options.camera in cameras
        assert options.style in (None, "geometric", "loose") and options.planner in (None, "symbolic", "vlm")
        assert options.arm is None or options.arm in arms
        assert isinstance(options.client, str) and 0 < len(options.client) <= 64


# -- parse_program -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def variables():
    from rovid.sketch_synth import ArrowSpec, CircleSpec, DrawOptions, Style, draw_sketch

    truth = draw_sketch(np.full((480, 640, 3), 128, np.uint8),
                        [[ArrowSpec((100.0, 100.0), (300.0, 200.0))], [CircleSpec((400.0, 300.0), 30.0, rotation_deg=45.0)]],
                        DrawOptions(style=Style.GEOMETRIC)).truth
    return keypoint_variables(truth)


NAMES = ["grasp", "release", "move_to", "follow", "lift", "rotate", "press", "pull", "push", "move", "pick", "pick_up",
         "release_gripper", "grasp_object", "open", "exec", "eval", "__import__", "getattr", "print", "os.system",
         "__builtins__.exec", "().__class__.__bases__[0].__subclasses__", "lambda: 0", "(yield)"]
ATOMS = ["tail1", "head1", "waypoints1", "center2", "angle2", "tail9", "starting_point1", "ending_point1", "waypoint1",
         "0.1", "-0.1", "+1", "1e309", "-1e309", "10", "11", "True", "None", "'x'", "b'x'", "f'{x}'", "...", "x.y", "x[0]",
         "[tail1, head1]", "[tail1, 0.1]", "[]", "(tail1,)", "{tail1}", "{'a': 1}", "*tail1", "**kw", "k=1", "x := 1",
         "lambda: 0", "not tail1", "tail1 + head1", "0x10", "1j", "__import__('os')", "[x for x in tail1]", "await x"]
STATEMENTS = ["import os", "from os import system", "x = 1", "del x", "pass", "return", "raise", "global x", "assert 0",
              "with open('f') as f: pass", "for i in range(9): grasp(tail1)", "while True: pass", "def f(): pass",
              "class A: pass", "try:\n  pass\nexcept: pass", "if 1: grasp(tail1)", "@dec\ndef f(): pass", "async def f(): pass",
              "grasp(tail1); release()", "#comment", "'''doc'''", "\\", "\t", "  grasp(tail1)", ""]


@st.composite
def python_ish(draw: st.DrawFn) -> str:
    lines = []
    for _ in range(draw(st.integers(0, 12))):
        kind = draw(st.integers(0, 4))
        if kind == 0:
            lines.append(draw(st.sampled_from(STATEMENTS)))
        elif kind == 1:  # nesting, bounded below CPython's recursion limits (see the xfail below)
            depth = draw(st.integers(1, 60))
            opener, closer = draw(st.sampled_from([("(", ")"), ("[", "]"), ("-", ""), ("f(", ")"), ("not ", "")]))
            lines.append(f"grasp({opener * depth}tail1{closer * depth})")
        elif kind == 2:
            lines.append(draw(st.text(max_size=40)))
        else:
            args = draw(st.lists(st.sampled_from(ATOMS), max_size=4))
            lines.append(f"{draw(st.sampled_from(NAMES))}({', '.join(args)})")
    return draw(st.sampled_from(["\n", "\r\n", ";", "\n\n", "\r"])).join(lines)


GOOD_LINES = ["grasp(tail1)", "follow(waypoints1)", "move_to(head1)", "release()", "lift(0.1)", "rotate(center2, angle2)",
              "move(tail1, waypoints1, head1)", "pick(center2)", "push([tail1, waypoints1, head1])", "press(center2)",
              "lift(-10)", "grasp_object(starting_point1)", "  release()", "release() # done"]
well_formed = st.lists(st.sampled_from(GOOD_LINES), min_size=1, max_size=8).map("\n".join)  # the accepting paths too


@FUZZ
@given(code=python_ish() | well_formed | st.text(max_size=200))
@example(code="grasp(tail1)\nmove_to(head1)\nrelease()")
@example(code="grasp(tail1)\x00")
@example(code="grasp(" + "(" * 300 + "tail1" + ")" * 300 + ")")
@example(code="\n".join(["release()"] * 65))
def test_parse_program_returns_calls_or_raises_program_error(variables, code: str) -> None:
    try:
        calls = parse_program(code, variables)
    except ProgramError as e:
        event("ProgramError")
        assert str(e)
    else:
        event("parsed")
        assert calls and all(isinstance(c, ProgramCall) and c.skill in SKILLS for c in calls)
        for c in calls:
            assert len(c.args) == len(SKILLS[c.skill].params)
            for a in c.args:
                assert (isinstance(a, float) and abs(a) <= 10.0) or a in variables or (isinstance(a, tuple) and set(a) <= set(variables))


@pytest.mark.parametrize("code", ["grasp(" + "-" * 5000 + "1)", "grasp(\ud800)"], ids=["deep-unary", "lone-surrogate"])
def test_parse_program_known_escapes(variables, code: str) -> None:
    with pytest.raises(ProgramError):
        parse_program(code, variables)


def test_extract_refuses_huge_stroke_coordinates_with_a_keypoint_error() -> None:
    from rovid.instruction import DEFAULT_PALETTE, KeypointError
    from rovid.keypoints import extract

    color = [int(v) for v in DEFAULT_PALETTE.entries[0].references[0]]
    doc = {"width": 640, "height": 480, "strokes": [{"color": color, "width": 5, "points": [[1e300, 2, 0], [300, 200, 1]]}]}
    with pytest.raises(KeypointError):
        extract(doc)


# -- against the running daemon ---------------------------------------------------------------------

def malformed_requests(n: int, seed: int = 0) -> list[tuple[bytes, str, bytes | None]]:
    """n (payload, encoding, attachment) submissions, each one wrong in some way."""
    rng = random.Random(seed)
    ok_attachment = b'{"camera": "top"}'
    color = [60, 200, 60]

    def garbage() -> bytes:
        return rng.randbytes(rng.randint(1, 2048))

    makers = [
        lambda: (garbage(), rng.choice(["image/png", "image/jpeg"]), ok_attachment),
        lambda: (png_bomb(rng.choice([30000, 4000, 641]), rng.choice([30000, 480, 3000])), "image/png", ok_attachment),
        lambda: (REAL_PNG[:rng.randint(0, len(REAL_PNG) - 1)], "image/png", ok_attachment),
        lambda: (b"\xff\xd8\xff\xc0\x00\x0b\x08" + struct.pack(">HH", 480, 640) + b"\x01\x01\x11\x00" + garbage(), "image/jpeg", ok_attachment),
        lambda: (_real(".png", (320, 240)), "image/png", ok_attachment),
        lambda: (_real(".bmp"), "image/png", ok_attachment),
        lambda: (REAL_PNG, rng.choice(["text/plain", "image/gif", "", "application/octet-stream"]), ok_attachment),
        lambda: (b"", "image/png", ok_attachment),
        lambda: (REAL_PNG, "image/png", rng.choice([None, b"", garbage(), b"[1, 2]", b'{"camera": "back"}', b'{"camera": "top", "x": 1}',
                                                     b'{"camera": "top", "style": 3}', b'{"camera": ' * 20000,
                                                     b'{"camera": "top", "request_id": "' + b"r" * 200 + b'"}'])),
        lambda: (rng.choice([b"[" * 50000, b"{not json", b'{"width": 640, "height": 480, "strokes": [NaN]}',
                             b'{"width": 640, "height": 480, "strokes": "no"}', b'{"width": 640, "height": 480}',
                             json.dumps({"width": 640, "height": 480, "strokes": [rng.choice([1, "x", {}, None])]}).encode(),
                             json.dumps({"width": 640, "height": 480, "strokes": [
                                 {"color": color, "width": rng.uniform(-5, 20),
                                  "points": [[rng.uniform(-100, 800), rng.uniform(-100, 600), t] for t in range(rng.randint(0, 6))]}]}).encode(),
                             json.dumps({"width": 640, "height": 480, "strokes": []}).encode()]),
                 "application/json", ok_attachment),
    ]
    return [makers[i % len(makers)]() for i in range(n)]


@pytest.mark.timeout(240)
def test_daemon_answers_every_malformed_submission_with_an_error(tmp_path: Path) -> None:
    import zenoh

    from daemon_harness import DaemonProcess

    d = DaemonProcess(tmp_path, "--skip-motion").start()
    try:
        codes: dict[str, int] = {}
        for k, (payload, encoding, attachment) in enumerate(malformed_requests(100)):
            t = time.monotonic()
            reply = d.json("jobs/submit", payload=payload, encoding=zenoh.Encoding(encoding) if encoding else None,
                           attachment=attachment, timeout=10.0)  # the harness raises on no reply
            assert time.monotonic() - t < 10.0
            assert "error" in reply, f"request {k} ({encoding}, {len(payload)} B) was accepted: {reply}"
            codes[reply["error"]["code"]] = codes.get(reply["error"]["code"], 0) + 1
        assert d.proc.poll() is None, "the daemon is still alive"
        assert "internal" not in codes, codes
        assert d.json("jobs")["jobs"] == [], "nothing malformed was queued"
        assert {"undecodable_image", "image_size_mismatch", "bad_encoding", "bad_attachment", "bad_vector_sketch",
                "empty_payload"} <= set(codes), codes
    finally:
        d.stop()
