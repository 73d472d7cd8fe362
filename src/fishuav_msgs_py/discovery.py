"""Where a run's Fast DDS discovery server listens, and how a process joins it (runner, workers, tools).

A multi-process run on one host with ``--discovery server`` (the node layout's default) has its participants
discover each other through one discovery server (``fishuav_swarm.launch.discovery``) instead of Fast DDS's simple
discovery, where every participant announces every endpoint to every other one. The server of a run in
``ROS_DOMAIN_ID`` d listens on loopback UDP port :func:`server_port` (``6600 + d``), so a tool started in another
shell with the same ``ROS_DOMAIN_ID`` finds it without being told (:func:`inspection_environment`). That range is
below every port Fast DDS opens by itself: the RTPS ports start at 7400 for domain 0, and each live participant on
the host holds one UDP port from 7000 up (7000, 7001, ... host-wide, across domains: Fast DDS's reservation of its
participant id), so a server on ``7000 + d`` could not start once d other participants were up. The kernel's
ephemeral ports start far above (32768).

Roles (Fast DDS reads both variables when a participant is created):

- workers are plain clients (``ROS_DISCOVERY_SERVER=127.0.0.1:PORT``, ``ROS_SUPER_CLIENT=FALSE``): the server
  tells each only about the endpoints of the topics it uses itself;
- the runner (the world, which checks that the whole graph is there, and the bag recorder) and the inspection
  tools are super clients (``ROS_SUPER_CLIENT=TRUE``): they learn every endpoint.
"""

from __future__ import annotations

import errno
import os
import socket
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

SERVER_ENV = "ROS_DISCOVERY_SERVER"
SUPER_CLIENT_ENV = "ROS_SUPER_CLIENT"
PORT_BASE = 6600  # the server of domain d listens on PORT_BASE + d (loopback UDP), below Fast DDS's 7000 + k
MAX_DOMAIN_ID = 232  # the RTPS port formula's limit


def server_port(domain_id: int) -> int:
    """The loopback UDP port of the discovery server of a run in ``domain_id``."""
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
    return PORT_BASE + domain_id


def server_address(domain_id: int) -> str:
    """The ``ROS_DISCOVERY_SERVER`` value for the server of ``domain_id`` (server id 0 on loopback)."""
    return f"127.0.0.1:{server_port(domain_id)}"


def client_environment(domain_id: int) -> dict[str, str]:
    """What a worker's environment needs to be a plain client of the run's server."""
    return {SERVER_ENV: server_address(domain_id), SUPER_CLIENT_ENV: "FALSE"}


def observer_environment(domain_id: int) -> dict[str, str]:
    """What the runner's or a tool's environment needs to see the whole graph (a super client)."""
    return {SERVER_ENV: server_address(domain_id), SUPER_CLIENT_ENV: "TRUE"}


def port_in_use(port: int) -> bool:
    """Whether some process holds loopback UDP ``port`` (a bind attempt; nothing is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


@contextmanager
def environment(values: Mapping[str, str]) -> Iterator[None]:
    """Set ``values`` in ``os.environ`` for the block (the participants created inside read them), then restore.

    A variable that was unset comes back as the empty string, not unset: Fast DDS (2.14) keeps the last value it
    read in a static and does not overwrite it when ``getenv`` finds nothing, so after one client participant
    every later participant of the process would still be a client of a server that is gone. Empty means "no
    server" and "not a super client" to Fast DDS and to :func:`inspection_environment`.
    """
    before = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in before.items():
            os.environ[name] = "" if value is None else value


def domain_id(environ: Mapping[str, str] = os.environ) -> int:
    """``ROS_DOMAIN_ID`` as ROS reads it (unset or empty: 0)."""
    text = environ.get("ROS_DOMAIN_ID", "").strip()
    return int(text) if text.isdigit() else 0


def inspection_environment(environ: Mapping[str, str] = os.environ) -> dict[str, str]:
    """What an inspection tool's environment needs to see the whole graph it inspects: ``{}`` for a graph with
    simple discovery, the super-client variables when a run of this ``ROS_DOMAIN_ID`` holds its server port.

    An explicit ``ROS_DISCOVERY_SERVER`` is kept as it is (``ROS_SUPER_CLIENT`` then defaults to TRUE: a tool
    needs every endpoint). Set the result with :func:`environment` around the tool's first node (its participant).
    """
    if environ.get(SERVER_ENV, "").strip():
        return {} if environ.get(SUPER_CLIENT_ENV, "").strip() else {SUPER_CLIENT_ENV: "TRUE"}
    domain = domain_id(environ)
    if domain > MAX_DOMAIN_ID or not port_in_use(server_port(domain)):
        return {}
    return observer_environment(domain)
