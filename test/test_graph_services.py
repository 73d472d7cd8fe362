"""The graph without parameter and type-description services (FISHUAV_GRAPH_SERVICES=0): same nodes, same flight."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import tagged_env, worker_pids

from fishuav_swarm.config import load_config
from fishuav_swarm.launch import launcher, worker
from fishuav_swarm.launch.graph import TYPE_DESCRIPTION_SERVICE, NodeSpec, agent_specs, make_node

ROOT = Path(__file__).resolve().parents[1]
PARAMETER_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters", "list_parameters",
                      "set_parameters", "set_parameters_atomically")


def test_services_are_on_by_default_in_every_layout(monkeypatch):
    monkeypatch.delenv(launcher.SERVICES_ENV, raising=False)
    assert launcher.services_default(3) is True  # packed
    assert launcher.services_default(30) is True  # agent, N = 27
    assert launcher.services_default(57) is True  # node, N = 27


@pytest.mark.parametrize(("value", "expected"), [("1", True), ("0", False)])
def test_the_environment_decides_the_services_for_every_layout(monkeypatch, value, expected):
    monkeypatch.setenv(launcher.SERVICES_ENV, value)
    assert launcher.services_default(3) is expected
    assert launcher.services_default(57) is expected


def test_a_worker_is_told_no_services_only_when_they_are_off():
    group = [NodeSpec("uav", 3), NodeSpec("diffusion", 3)]
    on = launcher.worker_argv(group, Path("c.yaml"), "dynamic", 10.0)
    off = launcher.worker_argv(group, Path("c.yaml"), "dynamic", 10.0, services=False)
    assert "--no-services" not in on
    assert [a for a in off if a != "--no-services"] == on
    assert off[off.index("--nodes") + 1] == "uav:3,diffusion:3"


def test_the_worker_reads_the_no_services_flag(tmp_path, capsys):
    # a config file that does not parse: the worker stops after its arguments, before any DDS
    (tmp_path / "bad.yaml").write_text("swarm: [")
    assert worker.main(["--config", str(tmp_path / "bad.yaml"), "--no-services", "--nodes", "uav:0"]) == 2


def _service_names(node) -> set[str]:
    return {srv.srv_name for srv in node.services}


def _parameters(node) -> dict[str, object]:
    return {name: p.value for name, p in node._parameters.items() if name != TYPE_DESCRIPTION_SERVICE}


@pytest.mark.parametrize("kind", ["uav", "diffusion", "attacker"])
def test_a_node_without_services_declares_the_same_parameters_and_endpoints(kind, ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 3}})
    spec = next(s for s in agent_specs(config) if s.kind == kind)
    full = make_node(spec, config, "dynamic", ros_context)
    bare = make_node(spec, config, "dynamic", ros_context, services=False)
    try:
        assert _parameters(bare) == _parameters(full) and len(_parameters(full)) > 10
        assert [p.topic_name for p in bare.publishers] == [p.topic_name for p in full.publishers]
        assert [s.topic_name for s in bare.subscriptions] == [s.topic_name for s in full.subscriptions]
        assert full._type_description_service.enabled and not bare._type_description_service.enabled
        assert not {name.rsplit("/", 1)[-1] for name in _service_names(bare)} & set(PARAMETER_SERVICES)
        if kind == "uav":  # the only node that starts parameter services at all
            assert {name.rsplit("/", 1)[-1] for name in _service_names(full)} >= set(PARAMETER_SERVICES)
    finally:
        bare.destroy_node()
        full.destroy_node()


def test_a_uav_without_services_flies_the_same_odometry(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 2}})
    full = make_node(NodeSpec("uav", 1), config, "dynamic", ros_context)
    bare = make_node(NodeSpec("uav", 1), config, "dynamic", ros_context, services=False)
    try:
        assert full.odometry_cdr() == bare.odometry_cdr()
    finally:
        bare.destroy_node()
        full.destroy_node()


@pytest.mark.slow
def test_the_agent_layout_without_services_writes_the_reference_trajectories(tmp_path):
    common = ["--scenario", "chase", "--n", "4", "--seed", "5", "--vehicle", "kinematic", "--duration", "6",
              "--quiet", "--no-plot", "--no-record"]
    env_run = [sys.executable, "-m", "fishuav_swarm.run"]
    subprocess.run([*env_run, "--engine", "reference", "--out", str(tmp_path / "ref"), *common], check=True,
                   cwd=ROOT, capture_output=True)
    env = dict(tagged_env(tmp_path.name), **{launcher.SERVICES_ENV: "0"})
    result = subprocess.run([*env_run, "--engine", "ros", "--layout", "agent", "--out", str(tmp_path / "ros"),
                             *common], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "ros" / "trajectories.csv").read_text() == (tmp_path / "ref" / "trajectories.csv").read_text()
    assert worker_pids(tmp_path.name) == []

