"""Shared test setup: DDS hygiene and a private rclpy context per test.

At import time (before any rclpy.init) every test run gets its own DDS domain and stays on this
host, so parallel runs and other ROS graphs on the machine never see each other. Values already
in the environment win (CI may pin them).
"""

from __future__ import annotations

import os

os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))  # 1..100, inside the 0..101 range
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import pytest  # noqa: E402


@pytest.fixture
def ros_context():
    """An initialised private rclpy Context, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


RUN_TAG = f"{os.getpid()}-{os.urandom(4).hex()}"  # unique per pytest session


def tagged_env(tag: str) -> dict[str, str]:
    """The environment for a runner whose worker processes :func:`worker_pids` should find (they inherit it)."""
    return dict(os.environ, FISHUAV_TEST_TAG=f"{RUN_TAG}-{tag}")


def worker_pids(tag: str, pattern: str = r"fishuav_swarm\.worker|^fw |fishuav_swarm\.launch\.discovery") -> list[int]:
    """Live worker processes (and discovery servers) started under ``tagged_env(tag)`` (not other runs on the
    machine). ``pattern`` is searched in the process name (``fw uav:3`` for a worker forked by the zygote) and in
    its command line."""
    import re
    from pathlib import Path

    found = []
    marker = f"FISHUAV_TEST_TAG={RUN_TAG}-{tag}".encode()
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            comm = (proc / "comm").read_text().strip()
            matches = re.search(pattern, comm) or re.search(pattern, cmdline)
            if matches and marker in (proc / "environ").read_bytes().split(b"\0"):
                state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    found.append(int(proc.name))
        except OSError:
            continue
    return found
