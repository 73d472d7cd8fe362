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


def tagged_env(tag: str) -> dict[str, str]:
    """The environment for a runner whose worker processes :func:`worker_pids` should find (they inherit it)."""
    return dict(os.environ, FISHUAV_TEST_TAG=tag)


def worker_pids(tag: str, pattern: str = "fishuav_swarm.worker") -> list[int]:
    """Live worker processes started under ``tagged_env(tag)`` (not other runs on the machine)."""
    import re
    from pathlib import Path

    found = []
    marker = f"FISHUAV_TEST_TAG={tag}".encode()
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            if re.search(pattern, cmdline) and marker in (proc / "environ").read_bytes().split(b"\0"):
                state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    found.append(int(proc.name))
        except OSError:
            continue
    return found
