"""drivers.registry: type name -> "module:Class", imported only when used; require_sdk."""

import collections
import json
import sys

import pytest

from drivers.arm import Arm
from drivers.errors import ConfigError, DriverError, MissingDependency
from drivers.registry import BackendRegistry, require_sdk

NO_SUCH_MODULE = "rovid_test_no_such_sdk_4f1c"


def test_register_and_resolve():
    arms = BackendRegistry("arm")
    arms.register("base", "drivers.arm:Arm")
    arms.register("ordered", "collections:OrderedDict")
    assert arms.kind == "arm"
    assert arms.resolve("base") is Arm
    assert arms.resolve("ordered") is collections.OrderedDict
    assert arms.types == ["base", "ordered"]


def test_types_are_sorted_and_empty_at_start():
    cameras = BackendRegistry("camera")
    assert cameras.types == []
    cameras.register("zed", "collections:OrderedDict")
    cameras.register("realsense", "collections:Counter")
    cameras.register("sim", "collections:deque")
    assert cameras.types == ["realsense", "sim", "zed"]


def test_unknown_type_lists_known_types():
    cameras = BackendRegistry("camera")
    cameras.register("sim", "collections:OrderedDict")
    cameras.register("realsense", "collections:Counter")
    with pytest.raises(ConfigError) as info:
        cameras.resolve("realsens")
    assert str(info.value) == "unknown camera type 'realsens'; known types: ['realsense', 'sim']"


def test_unknown_type_in_empty_registry():
    with pytest.raises(ConfigError, match=r"^unknown arm type 'sim'; known types: \[\]$"):
        BackendRegistry("arm").resolve("sim")


def test_same_registration_twice_is_idempotent():
    arms = BackendRegistry("arm")
    arms.register("sim", "collections:OrderedDict")
    arms.register("sim", "collections:OrderedDict")
    assert arms.types == ["sim"]
    assert arms.resolve("sim") is collections.OrderedDict


def test_conflicting_registration_is_refused_and_keeps_the_first():
    arms = BackendRegistry("arm")
    arms.register("sim", "collections:OrderedDict")
    with pytest.raises(ValueError) as info:
        arms.register("sim", "collections:Counter")
    assert str(info.value) == "arm type 'sim' is already registered as collections:OrderedDict"
    assert arms.resolve("sim") is collections.OrderedDict


@pytest.mark.parametrize("target", ["collections.OrderedDict", "collections", ""])
def test_bad_target_format(target):
    arms = BackendRegistry("arm")
    with pytest.raises(ValueError) as info:
        arms.register("sim", target)
    assert str(info.value) == f"registry target must be 'module:Class', got {target!r}"
    assert arms.types == []


def test_register_does_not_import():
    """A backend whose module (or SDK) is missing breaks only when a cell uses it."""
    arms = BackendRegistry("arm")
    arms.register("vendor", f"{NO_SUCH_MODULE}:VendorArm")
    arms.register("sim", "collections:OrderedDict")
    assert NO_SUCH_MODULE not in sys.modules
    assert arms.resolve("sim") is collections.OrderedDict
    with pytest.raises(ImportError):
        arms.resolve("vendor")


def test_resolve_backend_whose_sdk_is_missing_raises_missing_dependency(tmp_path, monkeypatch):
    module = "rovid_test_vendor_backend_4f1c"
    (tmp_path / f"{module}.py").write_text(
        "from drivers.registry import require_sdk\n"
        f"sdk = require_sdk({NO_SUCH_MODULE!r}, package='vendor-sdk', extra='hardware', backend='vendor')\n"
        "class VendorArm:\n"
        "    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    arms = BackendRegistry("arm")
    arms.register("vendor", f"{module}:VendorArm")
    with pytest.raises(MissingDependency, match=r"pip install 'rovid\[hardware\]'"):
        arms.resolve("vendor")
    assert module not in sys.modules


def test_require_sdk_missing_module():
    with pytest.raises(MissingDependency) as info:
        require_sdk(NO_SUCH_MODULE, package="xarm-python-sdk", extra="hardware", backend="xarm6")
    error = info.value
    assert isinstance(error, ImportError)
    assert isinstance(error, DriverError)
    message = str(error)
    assert message == (
        f"the xarm6 backend needs the Python package 'xarm-python-sdk' (module '{NO_SUCH_MODULE}'), "
        "which is not installed: pip install 'rovid[hardware]'"
    )
    assert isinstance(error.__cause__, ModuleNotFoundError)


def test_require_sdk_missing_module_is_caught_as_import_error():
    # Code that guards optional imports with `except ImportError` keeps working.
    try:
        require_sdk(NO_SUCH_MODULE, package="pyrealsense2", extra="hardware", backend="realsense")
    except ImportError as e:
        assert "'pyrealsense2'" in str(e)
        assert "pip install 'rovid[hardware]'" in str(e)
    else:
        pytest.fail("require_sdk did not raise for a missing module")


def test_require_sdk_existing_module_returns_it():
    assert require_sdk("json", package="json", extra="hardware", backend="test") is json
    import drivers.poses

    assert require_sdk("drivers.poses", package="rovid", extra="hardware", backend="test") is drivers.poses
