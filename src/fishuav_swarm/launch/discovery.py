"""A Fast DDS discovery server for one run: ``python -m fishuav_swarm.launch.discovery --port P``.

With Fast DDS's default (simple) discovery every participant of a run announces every endpoint to every other
participant, whether their topics match or not: in the node layout (57 participants, 1218 endpoints at N = 27)
that is a storm of reliable SEDP traffic over loopback which took 100-170 s to settle on the 2-core machine
(docs/performance.md, "Start-up of the agent and node layouts"). With a discovery server the participants are
its clients: each one talks to the server alone and learns from it only the endpoints of the topics it uses
itself (Fast DDS's discovery server v2 filters by topic). User traffic still flows directly between the
participants (shared memory, loopback UDP), so what the nodes exchange and fly is the same.

This process is the server: one DDS participant (role ``SERVER``, Fast DDS's well-known GUID prefix for server
id 0, listening on ``127.0.0.1:PORT``) and nothing else. It says ``ready`` on stdout once the participant exists,
then waits until its stdin closes (the runner's end) or a stop signal, and dies with its parent. Who joins it
how: :mod:`fishuav_msgs_py.discovery`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
from pathlib import Path

SERVER_GUID_PREFIX = "44.53.00.5f.45.50.52.4f.53.49.4d.41"  # Fast DDS's prefix of server id 0 (ROS_DISCOVERY_SERVER)
SERVER_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fishuav_ds_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fishuav_discovery_server" is_default_profile="true">
      <rtps>
        <prefix>{prefix}</prefix>
        <userTransports>
          <transport_id>fishuav_ds_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <discoveryProtocol>SERVER</discoveryProtocol>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
                <port>{port}</port>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def server_profile(port: int) -> str:
    """The XML profile that makes a process's participant the run's discovery server on ``127.0.0.1:port``."""
    if not 1 <= port <= 65535:
        raise ValueError(f"port must be in 1..65535, got {port}")
    return SERVER_PROFILE.format(prefix=SERVER_GUID_PREFIX, port=port)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fishuav_swarm.launch.discovery")
    parser.add_argument("--port", type=int, required=True, help="loopback UDP port the server listens on")
    args = parser.parse_args(argv)
    from fishuav_msgs_py.discovery import SERVER_ENV, SUPER_CLIENT_ENV  # noqa: PLC0415
    from fishuav_swarm.launch.worker import die_with_parent  # noqa: PLC0415

    die_with_parent()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
    with tempfile.TemporaryDirectory(prefix="fishuav-ds-") as scratch:
        profile = Path(scratch) / "discovery_server.xml"
        try:
            profile.write_text(server_profile(args.port))
        except ValueError as exc:
            print(f"discovery server: --port: {exc}", file=sys.stderr)
            return 2
        for name in (SERVER_ENV, SUPER_CLIENT_ENV):
            os.environ.pop(name, None)
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
        # rmw's LOCALHOST range adds a default metatraffic locator beside the server's own, which Fast DDS then
        # fails to open ("wasn't able to allocate the specified listening port"): the profile above already
        # keeps the server on loopback, so rmw is told to leave discovery as the profile says
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
        import rclpy  # noqa: PLC0415
        from rclpy.context import Context  # noqa: PLC0415

        context = Context()
        rclpy.init(context=context)
        try:  # the participant (and its listening port) comes with the first node
            node = rclpy.create_node("fishuav_discovery_server", context=context, start_parameter_services=False,
                                     enable_rosout=False)
        except Exception as exc:  # rclpy's RCLError: most likely the port is taken
            print(f"discovery server: could not listen on 127.0.0.1:{args.port} ({exc})", file=sys.stderr)
            rclpy.try_shutdown(context=context)
            return 3
        print("ready", flush=True)
        try:
            sys.stdin.read()  # until the runner closes the pipe (or dies)
        except (KeyboardInterrupt, SystemExit):
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
