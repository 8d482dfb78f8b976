"""Cell configuration (``cell.toml``): which arms and cameras a cell has and where they are.

Layout::

    name = "sim"                      # forms the key prefix rovi/<name>
    [sim]                             # a backend's own section (optional, any name)
    seed = 0
    [arms.<name>]                     # one table per arm
    type = "sim"                      # registered backend type
    ...                               # backend parameters, validated by the backend
    [cameras.<name>]
    type = "sim"
    ...
    [cameras.<name>.extrinsics.<arm>] # T_base_camera: the camera's pose in that arm's base frame
    xyz = [x, y, z]                   # metres
    quat_xyzw = [x, y, z, w]
    # ... or, instead of xyz / quat_xyzw, the file `rovid calibrate` wrote (relative to this file):
    file = "calib-top-xarm6.json"     # its camera serial must match the camera's ``serial``

Nothing here opens a device; see ``drivers.cell`` for that.
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from drivers.errors import ConfigError
from drivers.poses import Pose, make_pose, quat_to_matrix

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

NAME_RE = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")
CALIBRATION_FORMAT, CALIBRATION_VERSION = "rovid-hand-eye-calibration", 1  # as calibration/result.py writes


@dataclass(frozen=True)
class DeviceSpec:
    """One ``[arms.<name>]`` or ``[cameras.<name>]`` table: its backend type and parameters."""

    kind: str
    name: str
    type: str
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def where(self) -> str:
        return f"[{self.kind}s.{self.name}]"


@dataclass(frozen=True)
class CellConfig:
    """A parsed, validated cell. ``extrinsics[(camera, arm)]`` is T_base_camera;
    ``extrinsics_errors[(camera, arm)]`` says why a calibration file named for that pair cannot
    be used (missing, unreadable, another camera's): ``Cell.T_base_camera`` raises it, so jobs
    on that camera are refused while ``rovid calibrate`` can still open the cell."""

    name: str
    arms: dict[str, DeviceSpec]
    cameras: dict[str, DeviceSpec]
    extrinsics: dict[tuple[str, str], Pose]
    sections: dict[str, dict[str, Any]]
    source: str = "<dict>"
    extrinsics_errors: dict[tuple[str, str], str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_name(self.name, "name", self.source)
        if not self.arms and not self.cameras:
            raise ConfigError(f"{self.source}: the cell has no [arms.*] and no [cameras.*] table")
        for camera, arm in [*self.extrinsics, *self.extrinsics_errors]:
            if arm not in self.arms:
                raise ConfigError(
                    f"{self.source}: [cameras.{camera}.extrinsics.{arm}] names arm '{arm}', "
                    f"which is not in the cell (arms: {sorted(self.arms)})"
                )


def load_cell_config(path: str | Path) -> CellConfig:
    """Read and validate a ``cell.toml``; errors name the file and the bad field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as e:
        raise ConfigError(f"cell config {path} does not exist") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from e
    return parse_cell_config(data, source=str(path))


def parse_cell_config(data: dict[str, Any], source: str = "<dict>") -> CellConfig:
    """Validate a cell config already parsed from TOML."""
    data = dict(data)
    name = data.pop("name", None)
    if name is None:
        raise ConfigError(f"{source}: top-level 'name' (a string, e.g. name = \"lab1\") is missing")
    if not isinstance(name, str):
        raise ConfigError(f"{source}: top-level 'name' must be a string, got {type(name).__name__} {name!r}")
    arms = _devices(data.pop("arms", {}), "arm", source)
    camera_tables = data.pop("cameras", {})
    extrinsics: dict[tuple[str, str], Pose] = {}
    extrinsics_errors: dict[tuple[str, str], str] = {}
    if isinstance(camera_tables, dict):
        for cam, table in camera_tables.items():
            if isinstance(table, dict) and "extrinsics" in table:
                table = dict(table)
                for arm, pose in _table(table.pop("extrinsics"), f"[cameras.{cam}.extrinsics]", source).items():
                    where = f"[cameras.{cam}.extrinsics.{arm}]"
                    if isinstance(pose, dict) and "file" in pose:
                        try:
                            extrinsics[(cam, arm)] = load_calibration_pose(pose, where, source, cam, arm, table.get("serial"))
                        except CalibrationUnusable as e:
                            extrinsics_errors[(cam, arm)] = str(e)
                    else:
                        extrinsics[(cam, arm)] = parse_pose(pose, where, source)
                camera_tables = {**camera_tables, cam: table}
    cameras = _devices(camera_tables, "camera", source)
    sections = {}
    for key, value in data.items():
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: unknown top-level key '{key}' (expected name, [arms.*], [cameras.*] or a backend section)")
        sections[key] = value
    return CellConfig(name, arms, cameras, extrinsics, sections, source, extrinsics_errors)


class CalibrationUnusable(ConfigError):
    """A ``file = ...`` extrinsics entry whose file cannot be used (kept in ``extrinsics_errors``)."""


def load_calibration_pose(table: dict[str, Any], where: str, source: str, camera: str, arm: str, serial: Any) -> Pose:
    """T_base_camera from the result file of ``rovid calibrate`` named by ``file`` (relative to
    the cell file), checked for format, version, arm and the camera's ``serial`` when set."""
    if set(table) != {"file"} or not isinstance(table["file"], str):
        raise ConfigError(f"{source}: {where}: give either file = \"calibration.json\" (a string, alone) or xyz and quat_xyzw")
    path = Path(table["file"]).expanduser()
    if not path.is_absolute() and not source.startswith("<"):
        path = Path(source).parent / path
    redo = f"run `rovid calibrate --camera {camera} --arm {arm} --out {path}`"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationUnusable(f"{source}: {where}: camera {camera} is not calibrated: {path} does not exist; {redo}") from None
    except (OSError, ValueError) as e:
        raise CalibrationUnusable(f"{source}: {where}: cannot read {path} ({e}); {redo}") from e
    if not isinstance(doc, dict) or doc.get("format") != CALIBRATION_FORMAT or doc.get("version") != CALIBRATION_VERSION:
        found = (doc.get("format"), doc.get("version")) if isinstance(doc, dict) else type(doc).__name__
        raise CalibrationUnusable(f"{source}: {where}: {path} is not a {CALIBRATION_FORMAT} version {CALIBRATION_VERSION} "
                                  f"file (found {found}); {redo}")
    file_serial = _field(doc, "camera", "serial")
    if serial is not None and file_serial != serial:
        raise CalibrationUnusable(f"{source}: {where}: {path} calibrates camera serial {file_serial!r}, but camera {camera} "
                                  f"has serial {serial!r} (a swapped camera?); {redo}")
    file_arm = _field(doc, "arm", "name")
    if file_arm != arm:
        raise CalibrationUnusable(f"{source}: {where}: {path} is in the base frame of arm {file_arm!r}, not {arm!r}; {redo}")
    try:
        return parse_pose(doc.get("T_base_camera"), f"{path} T_base_camera", source)
    except ConfigError as e:
        raise CalibrationUnusable(f"{e}; {redo}") from e


def _field(doc: dict[str, Any], table: str, key: str) -> Any:
    value = doc.get(table)
    return value.get(key) if isinstance(value, dict) else None


def parse_pose(table: Any, where: str, source: str) -> Pose:
    """``{xyz = [m], quat_xyzw = [..]}`` -> 4x4 pose."""
    table = _table(table, where, source)
    unknown = set(table) - {"xyz", "quat_xyzw"}
    if unknown:
        raise ConfigError(f"{source}: {where}: unknown keys {sorted(unknown)} (a pose has xyz and quat_xyzw)")
    xyz = vector(table.get("xyz"), 3, f"{where}.xyz", source)
    quat = vector(table.get("quat_xyzw"), 4, f"{where}.quat_xyzw", source)
    if abs(np.linalg.norm(quat) - 1.0) > 1e-3:
        raise ConfigError(f"{source}: {where}.quat_xyzw has norm {np.linalg.norm(quat):.4f}, expected a unit quaternion")
    return make_pose(quat_to_matrix(quat), xyz)


def vector(value: Any, n: int, where: str, source: str = "config") -> np.ndarray:
    """A list of ``n`` finite numbers, or a ConfigError naming ``where``."""
    if not isinstance(value, (list, tuple)) or len(value) != n or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise ConfigError(f"{source}: {where} must be a list of {n} numbers, got {value!r}")
    out = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(out)):
        raise ConfigError(f"{source}: {where} must be finite, got {value!r}")
    return out


T = TypeVar("T")


def build_device_config(cls: type[T], spec: DeviceSpec, source: str = "cell.toml") -> T:
    """Instantiate a backend's config dataclass from a device table, naming bad fields."""
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(spec.params) - fields
    if unknown:
        raise ConfigError(f"{source} {spec.where}: unknown field(s) {sorted(unknown)}; type '{spec.type}' accepts {sorted(fields)}")
    try:
        return cls(**spec.params)
    except TypeError as e:
        raise ConfigError(f"{source} {spec.where}: {e}") from e
    except ConfigError as e:
        raise ConfigError(f"{source} {spec.where}: {e}") from e


def _devices(tables: Any, kind: str, source: str) -> dict[str, DeviceSpec]:
    out = {}
    for name, table in _table(tables, f"[{kind}s]", source).items():
        _check_name(name, f"[{kind}s.{name}]", source)
        table = dict(_table(table, f"[{kind}s.{name}]", source))
        type_name = table.pop("type", None)
        if not isinstance(type_name, str):
            raise ConfigError(f"{source}: [{kind}s.{name}] needs type = \"...\" (e.g. \"sim\")")
        out[name] = DeviceSpec(kind, name, type_name, table)
    return out


def _table(value: Any, where: str, source: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {where} must be a table, got {type(value).__name__}")
    return value


def _check_name(name: Any, where: str, source: str) -> None:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ConfigError(
            f"{source}: {where}: name {name!r} must start with a lowercase letter and use only a-z, 0-9, _ and - (at most 32)"
        )
