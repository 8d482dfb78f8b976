"""The tablet API's request checks: payload decoding, attachment options, rate limits, errors.

Every rejection is an ``ApiError`` whose ``to_reply()`` is the JSON error reply
``{"error": {"code", "message", "details"}}``; nothing a client sends can crash the daemon.
"""

from __future__ import annotations

import json
import re
import math
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from drivers.camera import Intrinsics

MAX_PAYLOAD = 8 * 1024 * 1024  # bytes
RASTER_ENCODINGS = ("image/png", "image/jpeg")
VECTOR_ENCODING = "application/json"
STYLES = ("geometric", "loose")
NAME_RE = re.compile(r"[A-Za-z0-9._:-]+")  # client names and request ids: nothing that could forge a log line
PLANNERS = ("symbolic", "vlm")


class ApiError(Exception):
    """A request the daemon refuses; ``code`` is stable, ``message`` says what to fix."""

    def __init__(self, code: str, message: str, **details: Any):
        super().__init__(message)
        self.code, self.message, self.details = code, message, details

    def to_reply(self) -> dict[str, Any]:
        return {"error": {"code": self.code, "message": self.message, "details": self.details}}


@dataclass(frozen=True)
class SubmitOptions:
    """The submit query's attachment. ``arm`` pins undigited symbols to an arm name."""

    camera: str
    style: str | None = None
    arm: str | None = None
    planner: str | None = None
    request_id: str | None = None
    client: str = "anonymous"


def parse_options(attachment: bytes | None, cameras: list[str], arms: list[str]) -> SubmitOptions:
    """Validate the attachment JSON against the cell's cameras and arms."""
    if not attachment:
        raise ApiError("missing_attachment", 'the submit query needs a JSON attachment, at least {"camera": "top"}')
    try:
        data = json.loads(attachment)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:  # RecursionError: nesting too deep
        raise ApiError("bad_attachment", f"the attachment is not JSON: {e}") from e
    if not isinstance(data, dict):
        raise ApiError("bad_attachment", "the attachment must be a JSON object")
    unknown = set(data) - {"camera", "style", "arm", "planner", "request_id", "client"}
    if unknown:
        raise ApiError("bad_attachment", f"unknown attachment fields {sorted(unknown)}", fields=sorted(unknown))
    camera = data.get("camera")
    if camera not in cameras:
        raise ApiError("unknown_camera", f"camera {camera!r} is not one of this cell's cameras {cameras}", cameras=cameras)
    _choice(data, "style", STYLES)
    _choice(data, "planner", PLANNERS)
    _choice(data, "arm", tuple(arms))
    for key, limit in (("request_id", 128), ("client", 64)):
        value = data.get(key)
        if value is not None and (not isinstance(value, str) or not NAME_RE.fullmatch(value) or len(value) > limit):
            raise ApiError("bad_attachment", f"{key} must be 1..{limit} characters of A-Z a-z 0-9 . _ : -")
    return SubmitOptions(camera, data.get("style"), data.get("arm"), data.get("planner"), data.get("request_id"),
                         data.get("client") or "anonymous")


def _choice(data: dict[str, Any], key: str, allowed: tuple[str, ...]) -> None:
    value = data.get(key)
    if value is not None and value not in allowed:
        raise ApiError("bad_attachment", f"{key} must be null or one of {list(allowed)}, got {value!r}")


def decode_sketch(payload: bytes, encoding: str, intrinsics: Intrinsics, max_bytes: int = MAX_PAYLOAD) -> np.ndarray | dict[str, Any]:
    """The sketch as ``rovid.keypoints.extract`` takes it: an RGB/RGBA array or a stroke dict,
    checked against the camera's image size."""
    if len(payload) > max_bytes:
        raise ApiError("payload_too_large", f"the sketch is {len(payload)} bytes; the limit is {max_bytes}", limit=max_bytes)
    if not payload:
        raise ApiError("empty_payload", "the submit query carries no sketch")
    size = (intrinsics.width, intrinsics.height)
    if encoding.split(";")[0] == VECTOR_ENCODING:
        return _vector(payload, size)
    if encoding.split(";")[0] not in RASTER_ENCODINGS:
        raise ApiError("bad_encoding", f"encoding {encoding!r} is not one of {[*RASTER_ENCODINGS, VECTOR_ENCODING]}")
    declared = raster_size(payload)  # checked before decoding: a small PNG can inflate to gigabytes
    if declared is None:
        raise ApiError("undecodable_image", f"the payload is neither a PNG nor a JPEG image (encoding {encoding})")
    if declared != size:
        raise ApiError("image_size_mismatch", f"the sketch is {declared[0]}x{declared[1]} px but the camera's images are "
                       f"{size[0]}x{size[1]}; draw on a full-resolution snapshot", expected=list(size))
    image = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ApiError("undecodable_image", f"the payload is not an 8-bit RGB or RGBA {encoding} image")
    if (image.shape[1], image.shape[0]) != size:
        raise ApiError("image_size_mismatch", f"the sketch is {image.shape[1]}x{image.shape[0]} px but the camera's images are "
                       f"{size[0]}x{size[1]}; draw on a full-resolution snapshot", expected=list(size))
    code = cv2.COLOR_BGRA2RGBA if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def raster_size(payload: bytes) -> tuple[int, int] | None:
    """(width, height) [px] from a PNG's IHDR or a JPEG's SOF header, without decoding; None when
    the payload is neither (OpenCV would otherwise also try BMP, TIFF, WebP, ... on any bytes)."""
    if payload[:8] == PNG_SIGNATURE and payload[12:16] == b"IHDR" and len(payload) >= 24:
        width, height = struct.unpack(">II", payload[16:24])
        return width, height
    if payload[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(payload):
        if payload[i] != 0xFF:
            return None
        marker = payload[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            i += 2
            continue
        if marker in JPEG_SOF:
            if i + 9 > len(payload):
                return None
            height, width = struct.unpack(">HH", payload[i + 5:i + 9])
            return width, height
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            return None
        i += 2 + struct.unpack(">H", payload[i + 2:i + 4])[0]
    return None


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:20]} is out of range")
    return value


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number a stroke may hold")


def _vector(payload: bytes, size: tuple[int, int]) -> dict[str, Any]:
    try:  # NaN / Infinity / 1e400 are refused here: stroke coordinates must be finite
        doc = json.loads(payload, parse_float=_finite, parse_constant=_no_constant)
    except (ValueError, RecursionError) as e:  # JSONDecodeError, UnicodeDecodeError; RecursionError: nesting too deep
        raise ApiError("bad_vector_sketch", f"the stroke JSON does not parse: {e}") from e
    if not isinstance(doc, dict) or not isinstance(doc.get("strokes"), list):
        raise ApiError("bad_vector_sketch", 'the stroke JSON must be {"width", "height", "strokes": [...]}')
    if (doc.get("width"), doc.get("height")) != size:
        raise ApiError("image_size_mismatch", f"the strokes are for {doc.get('width')}x{doc.get('height')} px but the camera's "
                       f"images are {size[0]}x{size[1]}", expected=list(size))
    for i, stroke in enumerate(doc["strokes"]):
        points = stroke.get("points") if isinstance(stroke, dict) else None
        if not isinstance(points, list):
            raise ApiError("bad_vector_sketch", f"stroke {i} has no 'points' list")
        for pt in points:
            if (not isinstance(pt, list) or len(pt) < 2 or not all(isinstance(v, (int, float)) for v in pt)
                    or not (-size[0] <= pt[0] <= 2 * size[0] and -size[1] <= pt[1] <= 2 * size[1])):
                raise ApiError("bad_vector_sketch", f"stroke {i}: point {str(pt)[:40]} is not [x, y, t] near the "
                               f"{size[0]}x{size[1]} image")
    return doc


class RateLimiter:
    """A token bucket per client: ``rate`` requests/s sustained, bursts of ``burst``."""

    def __init__(self, rate: float = 5.0, burst: int = 20):
        self.rate, self.burst = rate, burst
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def check(self, client: str) -> None:
        now = time.monotonic()
        with self._lock:
            tokens, last = self._buckets.get(client, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - last) * self.rate)
            if tokens < 1.0:
                raise ApiError("rate_limited", f"client {client!r} sends more than {self.rate:g} jobs/s; retry in "
                               f"{(1 - tokens) / self.rate:.1f} s", retry_after=round((1 - tokens) / self.rate, 2))
            self._buckets[client] = (tokens - 1.0, now)
