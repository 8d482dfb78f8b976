"""One place that turns ``--listen / --connect / --mode / --zenoh-config`` into a ``zenoh.Config``.

A config file (JSON5, zenoh's own format) is passed through unchanged, so deployments can set
TLS / mutual TLS, user-password authentication and access control there; the command-line
endpoints are added on top. Multicast scouting is off unless the file turns it on: a lab
network should name its endpoints.
"""

from __future__ import annotations

import argparse
import json

import zenoh


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to, e.g. tcp/10.0.0.5:7447")
    parser.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 config (TLS, authentication, access control)")
    parser.add_argument("--zenoh-mode", choices=("peer", "client"), default=None, help="zenoh mode (default peer)")


def zenoh_config(config_file: str | None = None, listen: list[str] | None = None, connect: list[str] | None = None,
                 mode: str | None = None) -> zenoh.Config:
    """The session config; a file's settings come first, endpoints and mode from flags on top."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode or not config_file:
        conf.insert_json5("mode", json.dumps(mode or "peer"))
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    return conf


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return zenoh_config(args.zenoh_config, args.listen, args.connect, args.zenoh_mode)
