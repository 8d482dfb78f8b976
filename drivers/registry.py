"""Backend registries: map a config ``type`` name to the class that implements it.

Entries are ``"module:Class"`` strings and are imported only when a cell uses them, so a
missing hardware SDK breaks only the backend that needs it. The composition root
(``rovid.backends``) fills the registries; this package knows no backend but its own.
"""

from __future__ import annotations

import importlib
from typing import Any, Generic, TypeVar

from drivers.errors import ConfigError, MissingDependency

D = TypeVar("D")


class BackendRegistry(Generic[D]):
    """Type names of one device kind (``arm`` or ``camera``) -> implementing classes."""

    def __init__(self, kind: str):
        self.kind = kind
        self._targets: dict[str, str] = {}

    def register(self, type_name: str, target: str) -> None:
        """Register ``type_name`` -> ``"package.module:ClassName"``."""
        if ":" not in target:
            raise ValueError(f"registry target must be 'module:Class', got {target!r}")
        if type_name in self._targets and self._targets[type_name] != target:
            raise ValueError(f"{self.kind} type '{type_name}' is already registered as {self._targets[type_name]}")
        self._targets[type_name] = target

    @property
    def types(self) -> list[str]:
        return sorted(self._targets)

    def resolve(self, type_name: str) -> type[D]:
        """The class for ``type_name``; ``ConfigError`` if unknown, ``MissingDependency`` if its
        SDK is absent."""
        if type_name not in self._targets:
            raise ConfigError(f"unknown {self.kind} type '{type_name}'; known types: {self.types}")
        module_name, _, attr = self._targets[type_name].partition(":")
        try:
            module = importlib.import_module(module_name)
        except MissingDependency:
            raise
        except ImportError as e:
            raise MissingDependency(f"{self.kind} type '{type_name}': cannot import {module_name}: {e}") from e
        try:
            return getattr(module, attr)
        except AttributeError as e:
            raise ConfigError(f"{self.kind} type '{type_name}': {module_name} has no class {attr}") from e


def require_sdk(module: str, *, package: str, extra: str, backend: str) -> Any:
    """Import a vendor SDK module for ``backend``, or say exactly what to install."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise MissingDependency(
            f"the {backend} backend needs the Python package '{package}' (module '{module}'), "
            f"which is not installed: pip install 'rovid[{extra}]'"
        ) from e
