"""The tablet API's request checks: payload decoding, attachment options, rate limits, errors.

Every rejection is an ``ApiError`` whose ``to_reply()`` is the JSON error reply
``{"error": {"code", "message", "details"}}``; nothing a client sends can crash the daemon.
"""

from __future__ import annotations

import json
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
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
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
        if value is not None and (not isinstance(value, str) or not 0 < len(value) <= limit):
            raise ApiError("bad_attachment", f"{key} must be a string of 1..{limit} characters")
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
    image = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ApiError("undecodable_image", f"the payload is not an 8-bit RGB or RGBA {encoding} image")
    if (image.shape[1], image.shape[0]) != size:
        raise ApiError("image_size_mismatch", f"the sketch is {image.shape[1]}x{image.shape[0]} px but the camera's images are "
                       f"{size[0]}x{size[1]}; draw on a full-resolution snapshot", expected=list(size))
    code = cv2.COLOR_BGRA2RGBA if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code)


def _vector(payload: bytes, size: tuple[int, int]) -> dict[str, Any]:
    try:
        doc = json.loads(payload)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ApiError("bad_vector_sketch", f"the stroke JSON does not parse: {e}") from e
    if not isinstance(doc, dict) or not isinstance(doc.get("strokes"), list):
        raise ApiError("bad_vector_sketch", 'the stroke JSON must be {"width", "height", "strokes": [...]}')
    if (doc.get("width"), doc.get("height")) != size:
        raise ApiError("image_size_mismatch", f"the strokes are for {doc.get('width')}x{doc.get('height')} px but the camera's "
                       f"images are {size[0]}x{size[1]}", expected=list(size))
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
