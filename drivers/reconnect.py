"""Bounded connection retries shared by the hardware drivers (xArm6, UR5, RealSense).

One try opens the device; a failed try is cleaned up before the next one; after the last try
``ConnectionLost`` is raised ``from`` the last error, with a message that says what to check.
Nothing retries forever and nothing sleeps unboundedly: ``attempts`` tries, ``delay`` seconds
apart (doubling, at most ``MAX_DELAY``).
"""

from __future__ import annotations

import ipaddress
import logging
import time
from dataclasses import dataclass
from typing import Callable, TypeVar

from drivers.clock import Clock, sleep_for
from drivers.errors import ConfigError, ConnectionLost, DriverError

log = logging.getLogger(__name__)

T = TypeVar("T")
MAX_DELAY = 5.0  # s, cap of the doubling delay between tries

# RFC 5737 documentation ranges: never a real device. configs/lab-cell.toml uses them as
# placeholders so a forgotten address fails at once instead of timing out on a random host.
PLACEHOLDER_NETWORKS = tuple(ipaddress.ip_network(n) for n in ("192.0.2.0/24", "198.51.100.0/24", "203.0.113.0/24"))


@dataclass(frozen=True)
class RetryPolicy:
    """How hard a driver tries to (re)connect: ``attempts`` tries, ``delay`` [s] before the
    second one, doubling after each failure up to ``MAX_DELAY``."""

    attempts: int = 3
    delay: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.attempts, int) or isinstance(self.attempts, bool) or not 1 <= self.attempts <= 20:
            raise ConfigError(f"connect_attempts: {self.attempts!r} must be an integer in 1..20")
        if not isinstance(self.delay, (int, float)) or not 0 <= self.delay <= MAX_DELAY:
            raise ConfigError(f"retry_delay: {self.delay!r} s must be in [0, {MAX_DELAY}]")


def check_ip(ip: object, field: str = "ip") -> str:
    """A valid IPv4/IPv6 address string, or ``ConfigError`` naming ``field``."""
    if not isinstance(ip, str):
        raise ConfigError(f"{field}: must be a string like \"192.168.1.185\", got {ip!r}")
    try:
        ipaddress.ip_address(ip)
    except ValueError as e:
        raise ConfigError(f"{field}: {ip!r} is not an IP address") from e
    return ip


def refuse_placeholder(ip: str, what: str, where: str) -> None:
    """``ConnectionLost`` at once for a documentation-range address (a placeholder left in the config)."""
    address = ipaddress.ip_address(ip)
    if any(address in net for net in PLACEHOLDER_NETWORKS):
        raise ConnectionLost(
            f"{what}: unreachable: {ip} is a placeholder address (RFC 5737 documentation range), "
            f"not a device; put the real address in {where}"
        )


def connect_with_retries(
    open_once: Callable[[], T],
    *,
    what: str,
    hint: str,
    policy: RetryPolicy,
    cleanup: Callable[[], None] | None = None,
    clock: Clock | None = None,
) -> T:
    """Call ``open_once`` until it succeeds, at most ``policy.attempts`` times.

    Any exception from a try counts as a failure (vendor SDKs raise bare ``Exception`` and
    ``RuntimeError``), except a ``DriverError`` other than ``ConnectionLost`` (a missing SDK, a
    bad config, an arm fault), which no retry can fix and is raised at once.
    ``cleanup`` runs after each failed try (its own failure is logged, not raised). The final
    error is ``ConnectionLost(what: ... hint) from`` the last failure. The delays are slept on
    ``clock`` (the cell's), or on the wall clock.
    """
    last_error: BaseException | None = None
    delay = policy.delay
    for attempt in range(1, policy.attempts + 1):
        try:
            return open_once()
        except ConnectionLost as e:
            last_error = e
        except DriverError:  # MissingDependency, ConfigError, ArmFault: no retry fixes them
            _cleanup(cleanup, what)
            raise
        except Exception as e:  # vendor SDKs raise bare Exception / RuntimeError
            last_error = e
        log.warning("%s: try %d/%d failed: %s", what, attempt, policy.attempts, last_error)
        _cleanup(cleanup, what)
        if attempt < policy.attempts and delay > 0:
            if clock is not None:
                sleep_for(clock, delay)
            else:
                time.sleep(delay)
            delay = min(2 * delay, MAX_DELAY)
    raise ConnectionLost(f"{what}: unreachable after {policy.attempts} tries ({last_error}); {hint}") from last_error


def _cleanup(cleanup: Callable[[], None] | None, what: str) -> None:
    if cleanup is None:
        return
    try:
        cleanup()
    except Exception as e:  # a half-open link may fail to close; the next try starts clean anyway
        log.warning("%s: cleanup after a failed try failed too: %s", what, e)
