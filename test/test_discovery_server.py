"""The run's Fast DDS discovery server (``--discovery server``, one host): who joins it how, and that it is only a
discovery path: clients still exchange their messages, learn only the endpoints of their own topics, and a run
through it writes the reference engine's trajectories."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import tagged_env, worker_pids

from fishuav_msgs_py import discovery
from fishuav_swarm.launch import launcher
from fishuav_swarm.launch.discovery import SERVER_GUID_PREFIX, server_profile

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = int(os.environ["ROS_DOMAIN_ID"])
WANTED_TOPICS = {f"/uav_{k}/{leaf}" for k in range(4) for leaf in ("odom", "cmd_vel", "diffusion", "estimate")}


def test_each_domain_has_its_own_port_below_every_port_fast_dds_takes_itself():
    assert discovery.server_port(0) == 6600 and discovery.server_port(101) == 6701
    # RTPS: 7400 + 250 d + ... for every participant of domain d >= 0; participant-id reservations: 7000 + k
    assert discovery.server_port(232) < 7000
    assert len({discovery.server_port(d) for d in range(233)}) == 233
    for bad in (-1, 233):
        with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
            discovery.server_port(bad)
    assert discovery.client_environment(5) == {"ROS_DISCOVERY_SERVER": "127.0.0.1:6605", "ROS_SUPER_CLIENT": "FALSE"}
    assert discovery.observer_environment(5) == {"ROS_DISCOVERY_SERVER": "127.0.0.1:6605", "ROS_SUPER_CLIENT": "TRUE"}


@pytest.mark.parametrize(("requested", "layout", "part", "expected"), [
    ("simple", "node", None, "simple"),
    ("server", "node", None, "server"),
    ("server", "agent", None, "server"),
    ("server", "packed", None, "server"),
    ("server", "single", None, "simple"),  # one participant: nothing to discover
    ("simple", "agent", launcher.Part(1, 2), "simple"),  # across hosts
    ("auto", "node", None, "server"),  # the default: the node layout's 56 participants start 4-5x faster
    ("auto", "agent", None, "simple"),
    ("auto", "packed", None, "simple"),
    ("auto", "single", None, "simple"),
    ("auto", "node", launcher.Part(1, 2), "simple"),  # across hosts
])
def test_a_server_by_default_for_the_node_layout_on_one_host_and_never_for_one_participant(requested, layout, part,
                                                                                           expected):
    assert launcher.discovery_mode(requested, layout, part) == expected
    assert launcher.DISCOVERY_MODES[0] == "auto"  # the default


@pytest.mark.parametrize(("mode", "layout", "env", "expected"), [
    ("server", "node", {}, False),  # the start-up load breaks Fast DDS's shared-memory port locks
    ("server", "agent", {}, False),
    ("server", "packed", {}, True),
    ("simple", "node", {}, True),
    ("server", "node", {"FISHUAV_SHARED_MEMORY": "1"}, True),
    ("simple", "packed", {"FISHUAV_SHARED_MEMORY": "0"}, False),
    ("simple", "packed", {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}, False),
    ("server", "node", {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "FISHUAV_SHARED_MEMORY": "1"}, False),
])
def test_shared_memory_is_left_out_for_the_agent_and_node_layouts_through_a_server(mode, layout, env, expected,
                                                                               monkeypatch):
    for name in ("FISHUAV_SHARED_MEMORY", "FASTDDS_BUILTIN_TRANSPORTS"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert launcher.shared_memory_wanted(mode, layout) is expected


def test_a_bad_shared_memory_switch_is_refused_naming_it(monkeypatch):
    monkeypatch.setenv("FISHUAV_SHARED_MEMORY", "yes")
    with pytest.raises(launcher.LaunchError, match="FISHUAV_SHARED_MEMORY"):
        launcher.shared_memory_wanted("server", "node")


def test_without_shared_memory_even_a_small_run_gets_a_udp_only_profile(tmp_path, monkeypatch):
    monkeypatch.delenv("FASTDDS_BUILTIN_TRANSPORTS", raising=False)
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in launcher.ros_environment(5, 10, tmp_path, fleet=4)
    # simple discovery keeps the LOCALHOST range: its participants find each other through its localhost peers
    simple = launcher.ros_environment(5, 10, tmp_path, fleet=4, shared_memory=False)
    assert simple["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env = launcher.ros_environment(5, 10, tmp_path, fleet=4, shared_memory=False, server=True)
    profile = ET.fromstring(Path(env["FASTDDS_DEFAULT_PROFILES_FILE"]).read_text())
    ns = {"dds": "http://www.eprosima.com"}
    transports = profile.findall("dds:profiles/dds:transport_descriptors/dds:transport_descriptor", ns)
    assert [t.findtext("dds:type", namespaces=ns) for t in transports] == ["UDPv4"]
    assert [a.text for a in transports[0].findall("dds:interfaceWhiteList/dds:address", ns)] == ["127.0.0.1"]
    assert profile.findtext("dds:profiles/dds:participant/dds:rtps/dds:useBuiltinTransports", namespaces=ns) == "false"
    # rmw_fastrtps's LOCALHOST range would add its own shared-memory transport: the profile decides instead
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_a_node_layout_worker_through_the_server_has_no_shared_memory_transport(tmp_path, monkeypatch):
    """What a worker's participant really gets from that environment: no Fast DDS shared-memory thread, and
    sockets on 127.0.0.1 alone (a participant with the LOCALHOST range gets both, whatever its profile says)."""
    for name in ("FISHUAV_SHARED_MEMORY", "FASTDDS_BUILTIN_TRANSPORTS"):
        monkeypatch.delenv(name, raising=False)
    env = launcher.ros_environment(DOMAIN, 10, tmp_path, fleet=4,
                                   shared_memory=launcher.shared_memory_wanted("server", "node"), server=True)
    probe = ("import os, time, rclpy; rclpy.init(); n = rclpy.create_node('transport_probe'); time.sleep(1.0); "
             "tasks = os.listdir('/proc/self/task'); "
             "print(' '.join(open(f'/proc/self/task/{t}/comm').read().strip() for t in tasks))")
    child = dict(os.environ, **env, **discovery.client_environment(DOMAIN))
    threads = subprocess.run([sys.executable, "-c", probe], env=child, capture_output=True, text=True, timeout=60,
                             check=True).stdout.split()
    assert any(t.startswith("dds.udp") for t in threads), threads
    assert not any(t.startswith("dds.shm") for t in threads), threads
    child_simple = dict(os.environ, **launcher.ros_environment(DOMAIN, 10, tmp_path / "simple", fleet=4))
    (tmp_path / "simple").mkdir(exist_ok=True)
    threads = subprocess.run([sys.executable, "-c", probe], env=child_simple, capture_output=True, text=True,
                             timeout=60, check=True).stdout.split()
    assert any(t.startswith("dds.shm") for t in threads), threads  # the check above can fail


def test_a_server_cannot_serve_a_multi_host_part_and_unknown_modes_are_refused():
    with pytest.raises(ValueError, match="multi-host"):
        launcher.discovery_mode("server", "node", launcher.Part(2, 2))
    with pytest.raises(ValueError, match="discovery must be one of"):
        launcher.discovery_mode("multicast", "node")


def test_the_cli_refuses_a_server_for_a_part_with_exit_code_2():
    result = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--engine", "ros", "--part", "1/2",
                             "--discovery", "server", "--n", "4", "--quiet"], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2 and "--discovery" in result.stderr


def test_the_server_profile_is_a_loopback_server_with_the_well_known_prefix():
    root = ET.fromstring(server_profile(7042))
    ns = {"dds": "http://www.eprosima.com"}
    participant = root.find("dds:profiles/dds:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext("dds:rtps/dds:prefix", namespaces=ns) == SERVER_GUID_PREFIX
    builtin = participant.find("dds:rtps/dds:builtin", ns)
    assert builtin.findtext("dds:discovery_config/dds:discoveryProtocol", namespaces=ns) == "SERVER"
    udp = builtin.find("dds:metatrafficUnicastLocatorList/dds:locator/dds:udpv4", ns)
    assert (udp.findtext("dds:address", namespaces=ns), udp.findtext("dds:port", namespaces=ns)) == ("127.0.0.1",
                                                                                                     "7042")
    whitelist = root.findall("dds:profiles/dds:transport_descriptors/dds:transport_descriptor/"
                             "dds:interfaceWhiteList/dds:address", ns)
    assert [a.text for a in whitelist] == ["127.0.0.1"]  # nothing leaves loopback
    for bad in (0, 70000):
        with pytest.raises(ValueError, match="port"):
            server_profile(bad)


def test_the_environment_block_restores_and_leaves_unset_variables_empty(monkeypatch):
    monkeypatch.setenv("ROS_SUPER_CLIENT", "FALSE")
    monkeypatch.delenv("ROS_DISCOVERY_SERVER", raising=False)
    with discovery.environment(discovery.observer_environment(9)):
        assert os.environ["ROS_DISCOVERY_SERVER"] == "127.0.0.1:6609" and os.environ["ROS_SUPER_CLIENT"] == "TRUE"
    assert os.environ["ROS_SUPER_CLIENT"] == "FALSE"
    # empty, not unset: Fast DDS keeps the last value it read of a variable that getenv no longer finds
    assert os.environ["ROS_DISCOVERY_SERVER"] == ""
    with discovery.environment({}):
        pass


def _free_domain() -> int:
    for domain in range(101, 0, -1):
        if not discovery.port_in_use(discovery.server_port(domain)):
            return domain
    raise AssertionError("no free discovery port")


def _held_server_ports() -> set[int]:
    return {d for d in range(discovery.MAX_DOMAIN_ID + 1) if discovery.port_in_use(discovery.server_port(d))}


def test_live_participants_hold_no_domains_server_port():
    """Each live Fast DDS participant on the host holds one UDP port from 7000 up (its participant-id
    reservation): with servers on 7000 + d, the CI run in domain 1 could not start its server once the topic tool
    and the runner's own participant were up (exit 3, twice)."""
    import rclpy
    from rclpy.context import Context

    before = _held_server_ports()
    contexts, nodes = [], []
    try:
        for k in range(4):
            context = Context()
            rclpy.init(context=context)
            contexts.append(context)
            nodes.append(rclpy.create_node(f"port_probe_{k}", context=context, start_parameter_services=False))
        assert _held_server_ports() - before == set()
        held = [port for port in range(7000, 7200) if discovery.port_in_use(port)]
        assert len(held) >= 4  # the reservations this test is about are still where it expects them
    finally:
        for node in nodes:
            node.destroy_node()
        for context in contexts:
            rclpy.try_shutdown(context=context)


def test_a_tool_joins_a_server_only_when_one_holds_the_domains_port():
    domain = _free_domain()
    environ = {"ROS_DOMAIN_ID": str(domain)}
    assert discovery.inspection_environment(environ) == {}
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", discovery.server_port(domain)))
        assert discovery.port_in_use(discovery.server_port(domain))
        assert discovery.inspection_environment(environ) == discovery.observer_environment(domain)
        with pytest.raises(launcher.LaunchError, match=f"port {discovery.server_port(domain)}.*in use"):
            launcher.DiscoveryServer(domain, dict(os.environ, ROS_DOMAIN_ID=str(domain)))
    explicit = {"ROS_DISCOVERY_SERVER": "10.0.0.9:11811"}
    assert discovery.inspection_environment(explicit) == {"ROS_SUPER_CLIENT": "TRUE"}
    assert discovery.inspection_environment(dict(explicit, ROS_SUPER_CLIENT="FALSE")) == {}
    assert discovery.inspection_environment({"ROS_DISCOVERY_SERVER": " ", "ROS_DOMAIN_ID": str(domain)}) == {}


def test_clients_exchange_messages_and_learn_only_their_own_topics_super_clients_all():
    """Three in-process participants through a real server: a publisher and a subscriber of /ds_a (plain
    clients), a publisher of /ds_b (plain client), and a super client that sees both topics."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    server = launcher.DiscoveryServer(DOMAIN, dict(os.environ))
    contexts, nodes = [], []

    def participant(name: str, env: dict[str, str]):
        context = Context()
        rclpy.init(context=context)
        with discovery.environment(env):
            node = rclpy.create_node(name, context=context, start_parameter_services=False)
        contexts.append(context)
        nodes.append(node)
        return node

    try:
        server.wait_ready()
        client = discovery.client_environment(DOMAIN)
        talker, listener, other = (participant(n, client) for n in ("ds_talker", "ds_listener", "ds_other"))
        observer = participant("ds_observer", discovery.observer_environment(DOMAIN))
        publisher = talker.create_publisher(String, "/ds_a", 10)
        got: list[str] = []
        listener.create_subscription(String, "/ds_a", lambda m: got.append(m.data), 10)
        other.create_publisher(String, "/ds_b", 10)
        executor = SingleThreadedExecutor(context=contexts[1])
        executor.add_node(listener)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (got and observer.count_publishers("/ds_b") == 1
                                                   and observer.count_subscribers("/ds_a") == 1):
            publisher.publish(String(data="hello"))
            executor.spin_once(timeout_sec=0.1)
        assert got and got[0] == "hello"
        assert observer.count_publishers("/ds_b") == 1 and observer.count_subscribers("/ds_a") == 1
        assert observer.count_publishers("/ds_a") == 1
        time.sleep(1.0)  # give the server time it does not need: a plain client never hears of /ds_b
        assert listener.count_publishers("/ds_b") == 0 and talker.count_publishers("/ds_b") == 0
        assert listener.count_publishers("/ds_a") == 1
        executor.shutdown()
    finally:
        for node in nodes:
            node.destroy_node()
        for context in contexts:
            rclpy.try_shutdown(context=context)
        server.close()
    assert server.proc.returncode == 0
    assert os.environ.get("ROS_DISCOVERY_SERVER", "") == ""  # the pytest process's later participants: simple


@pytest.mark.slow
def test_a_node_layout_run_through_the_server_writes_the_reference_trajectories_and_a_tool_sees_it(tmp_path):
    """N = 4 in the node layout (10 processes) with ``--discovery server``. Paced so that the topic tool, started in
    another process with only ROS_DOMAIN_ID in common, lists the live graph through the server (the tool's
    participant, up before the server, must not take the server's port: the retry this test once had for "the
    server did not start" was that, see test_live_participants_hold_no_domains_server_port)."""
    common = ["--scenario", "evade", "--n", "4", "--seed", "3", "--vehicle", "kinematic", "--duration", "30",
              "--quiet", "--no-plot", "--no-record"]
    run = [sys.executable, "-m", "fishuav_swarm.run"]
    subprocess.run([*run, "--engine", "reference", "--out", str(tmp_path / "ref"), *common], check=True, cwd=ROOT,
                   capture_output=True, timeout=300)
    out = tmp_path / "ros"
    proc, stderr, listed, topics = _fly_and_list(run, out, common, tmp_path.name)
    assert proc.returncode == 0, stderr[-2000:]
    assert listed is not None and "joining it as a super client" in listed.stderr, listed and listed.stderr
    assert WANTED_TOPICS <= topics, sorted(topics)  # seen while the run flew
    summary = json.loads((out / "summary.json").read_text())
    assert summary["discovery"] == "server" and summary["processes"] == 10 and summary["transport"] == "udp"
    assert (out / "trajectories.csv").read_text() == (tmp_path / "ref" / "trajectories.csv").read_text()
    with open(out / "trajectories.csv") as f:
        assert {row["agent"] for row in csv.DictReader(f)} >= {"0", "1", "2", "3"}
    assert worker_pids(tmp_path.name) == []  # workers and the server are gone
    assert not discovery.port_in_use(discovery.server_port(DOMAIN))


def _fly_and_list(run: list[str], out: Path, common: list[str], tag: str):
    """The paced node-layout run through a server, and the topic tool's look at it while it flies."""
    proc = subprocess.Popen([*run, "--engine", "ros", "--layout", "node", "--discovery", "server", "--rtf", "2",
                             "--out", str(out), *common],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=tagged_env(tag))
    tool_env = {k: v for k, v in os.environ.items() if k not in ("ROS_DISCOVERY_SERVER", "ROS_SUPER_CLIENT")}
    listed, topics = None, set()
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None and not WANTED_TOPICS <= topics:
            listed = subprocess.run([sys.executable, "-m", "fishuav_msgs_py.topic", "list", "--spin-time", "1"],
                                    cwd=ROOT, capture_output=True, text=True, timeout=60, env=tool_env)
            topics = set(listed.stdout.split()) if listed.returncode == 0 else set()
        _, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, stderr, listed, topics
