"""A small ``ros2 service`` stand-in: ``call NAME TYPE [YAML]`` and ``list``.

``call`` fills the request from a YAML mapping (nested mappings for nested messages; fields left
out keep their defaults; an unknown field is refused before anything is sent), waits for the
service, calls it once and prints the request and the response as ros2cli does
(``requester: making request: ...`` then ``response:`` and the response as YAML). Under a full
ROS 2 install, use the real ``ros2 service``.

Usage::

    scripts/service call /env/describe gdpsr_msgs/srv/DescribeEnv
    scripts/service call /agent/save gdpsr_msgs/srv/SaveModel "{path: /tmp/ckpt}"
    scripts/service list [-t]

Exit status: 0 answered, 1 no answer or no such service, 2 usage (a bad type or request).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from typing import Any

import yaml
from rclpy.node import Node

from gdpsr_env.ros.topic_cli import DISCOVERY_WAIT, _spin_until, message_to_plain, run_verb

#: Seconds to wait for the service to appear, and then for its answer.
SERVICE_WAIT = 10.0


class UsageError(ValueError):
    """A bad service type or request."""


def import_service_type(type_name: str) -> type:
    """Return the service class for ``pkg/srv/Name`` (or ``pkg/Name``)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "srv", parts[1]]
    if len(parts) != 3 or parts[1] != "srv" or not all(p.isidentifier() for p in parts):
        raise UsageError(f"not a service type name: {type_name!r} (pkg/srv/Name)")
    try:
        module = importlib.import_module(f"{parts[0]}.srv")
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise UsageError(f"unknown service type {type_name!r}: {exc}") from exc


def fill(msg: Any, values: Any, where: str = "request") -> Any:
    """Set the fields of ``msg`` from the mapping ``values`` (recursively); return ``msg``."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise UsageError(f"{where}: expected a mapping of field names, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise UsageError(f"{where}: no field {name!r} (fields: {', '.join(fields)})")
        current = getattr(msg, name)
        try:
            if hasattr(current, "get_fields_and_field_types"):
                fill(current, value, f"{where}.{name}")
            else:
                setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise UsageError(f"{where}.{name}: {value!r} does not fit {fields[name]}") from exc
    return msg


def _type_text(srv_type: type) -> str:
    module = srv_type.__module__.split(".")[0]
    return f"{module}.srv.{srv_type.__name__}"


def cmd_call(node: Node, args: argparse.Namespace) -> int:
    """Call the service once and print the exchange."""
    srv_type = import_service_type(args.type)
    try:
        values = yaml.safe_load(args.values) if args.values else None
    except yaml.YAMLError as exc:
        raise UsageError(f"the request is not YAML: {exc}") from exc
    request = fill(srv_type.Request(), values)
    client = node.create_client(srv_type, args.name)
    deadline = time.monotonic() + args.timeout
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            print(f"error: service {args.name} not available", file=sys.stderr)
            return 1
        _spin_until(node, lambda: False, 0.1)
    fields = ", ".join(f"{k}={v!r}" for k, v in message_to_plain(request).items())
    print(f"requester: making request: {_type_text(srv_type)}_Request({fields})")
    print()
    future = client.call_async(request)
    _spin_until(node, future.done, args.timeout)
    if not future.done() or future.result() is None:
        print(f"error: no answer from {args.name} in {args.timeout} s", file=sys.stderr)
        return 1
    print("response:")
    print(yaml.safe_dump(message_to_plain(future.result()), sort_keys=False).rstrip())
    return 0


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print the services of the graph (with types for ``-t``)."""
    _spin_until(node, lambda: False, args.spin_time)
    for name, types in sorted(node.get_service_names_and_types()):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = argparse.ArgumentParser(prog="scripts/service", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("call", help="call a service once")
    p.add_argument("name")
    p.add_argument("type", help="service type, e.g. gdpsr_msgs/srv/DescribeEnv")
    p.add_argument("values", nargs="?", help="the request as a YAML mapping")
    p.add_argument("--timeout", type=float, default=SERVICE_WAIT)
    p.set_defaults(func=cmd_call)
    p = sub.add_parser("list", help="list services")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each type")
    p.add_argument("--spin-time", type=float, default=DISCOVERY_WAIT)
    p.set_defaults(func=cmd_list)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one verb (exit status: see the module's docstring)."""
    return run_verb(build_parser().parse_args(argv), "gdpsr_service_cli", {UsageError: 2})


if __name__ == "__main__":
    sys.exit(main())
