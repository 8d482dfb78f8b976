"""systemd notifications (Type=notify): READY, WATCHDOG, STOPPING, STATUS, without a dependency.

Writes datagrams to ``$NOTIFY_SOCKET`` as ``sd_notify(3)`` does; does nothing outside systemd.
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger("rovid.sd_notify")


def notify(message: str) -> bool:
    """Send ``message`` (e.g. ``"READY=1"``); False when not under systemd or when the socket
    cannot be reached (like ``sd_notify(3)``, a failed notification never stops the daemon)."""
    address = os.environ.get("NOTIFY_SOCKET")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]  # abstract namespace
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.connect(address)
            sock.sendall(message.encode())
    except OSError as e:
        log.warning("sd_notify %r to NOTIFY_SOCKET=%s failed: %s", message.split("=")[0], os.environ.get("NOTIFY_SOCKET"), e)
        return False
    return True


def watchdog_interval() -> float | None:
    """Half the watchdog period systemd asks for [s] (WATCHDOG_USEC), or None."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec or (os.environ.get("WATCHDOG_PID") not in (None, str(os.getpid()))):
        return None
    try:
        period = int(usec)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not a number of microseconds; no watchdog pings", usec)
        return None
    return period / 2e6 if period > 0 else None
