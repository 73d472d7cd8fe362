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
