"""After the warm-up, flying the ROS graph compiles no numba specialisation the warm-up did not.

A fresh install has only what ``warm_up`` compiled in its numba cache. Any kernel signature that only the graph's
nodes reach (for example read-only arrays decoded from CDR bytes) is compiled at the first step instead, in every
worker at once: in a fresh-clone CI run the first node-layout run of the suite lost all four agents at t = 0.2 s
that way (their diffusion workers were compiling the decide kernel past the first barrier's 20 s). The check runs
in a fresh interpreter: ``warm_up``, then the in-process ``single`` layout (the same nodes as every layout), then
every numba dispatcher of the fishuav packages is asked whether it gained a signature.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import json, sys
    from numba.core.registry import CPUDispatcher
    from fishuav_swarm.launch.zygote import warm_up

    def dispatchers():
        found = {}
        for name, module in list(sys.modules.items()):
            if not name.startswith("fishuav") or module is None:
                continue
            for attr, value in list(vars(module).items()):
                if isinstance(value, CPUDispatcher):
                    found[f"{value.py_func.__module__}.{value.py_func.__qualname__}"] = value
        return found

    warm_up(every_path=sys.argv[2] == "every")
    from fishuav_swarm import run
    from fishuav_swarm.launch import graph  # noqa: F401 (the node modules and their cores)
    before = {key: set(d.signatures) for key, d in dispatchers().items()}
    for vehicle in ("dynamic", "kinematic"):
        code = run.main(["--engine", "ros", "--layout", "single", "--scenario", "evade", "--n", "4", "--seed", "3",
                         "--vehicle", vehicle, "--duration", "1", "--quiet", "--no-plot", "--no-record",
                         "--out", f"{sys.argv[1]}/{vehicle}"])
        assert code == 0, code
    new = {}
    for key, d in dispatchers().items():
        added = set(d.signatures) - before.get(key, set())
        if added and (sys.argv[2] == "every" or key.startswith(tuple(sys.argv[3].split(",")))):
            new[key] = sorted(str(s) for s in added)
    print("NEW " + json.dumps(new))
""")


def _fresh_interpreter_result(script: str, args: list[str], prefix: str, timeout: float):
    """Run ``script`` with ``args`` in a fresh interpreter; the JSON of its last stdout line starting ``prefix``."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-c", script, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    line = [line for line in result.stdout.splitlines() if line.startswith(prefix)][-1]
    return json.loads(line[len(prefix):])


def _new_signatures(tmp_path: Path, every_path: bool, scope: str = "") -> dict[str, list[str]]:
    return _fresh_interpreter_result(SCRIPT, [str(tmp_path), "every" if every_path else "zygote", scope], "NEW ",
                                     timeout=600)


@pytest.mark.slow
def test_the_full_warm_up_leaves_nothing_for_a_graph_run_to_compile(tmp_path):
    """``dev.py``'s warm-up (``every_path``): no node, world or output of a graph run compiles anything more."""
    assert _new_signatures(tmp_path, every_path=True) == {}


@pytest.mark.slow
def test_the_zygote_warm_up_covers_what_the_agents_compute(tmp_path):
    """The zygote's own warm-up (the one every forked worker inherits): the agents' and vehicles' kernels (swarm
    cores, vehicle dynamics, attacker) compile nothing more in the nodes than in the reference engine."""
    scope = "fishuav_swarm.core,fishuav_dynamics.core,fishuav_attacker.core"
    assert _new_signatures(tmp_path, every_path=False, scope=scope) == {}


TYPE_SUPPORT_SCRIPT = textwrap.dedent("""
    import json, sys
    import rclpy
    from rclpy.context import Context
    from fishuav_swarm.config import load_config
    from fishuav_swarm.launch.graph import NodeSpec, make_node
    from fishuav_swarm.launch.zygote import warm_up_type_support

    if sys.argv[1] == "warm":
        warm_up_type_support()
    before = set(sys.modules)
    context = Context()
    rclpy.init(context=context)
    nodes = []
    for scenario in ("evade", "pack"):  # one attacker (index -1) and a pack (indices 0..)
        config = load_config(scenario, overrides={"swarm": {"n": 2}})
        attacker = NodeSpec("attacker", -1 if scenario == "evade" else 0)
        for spec in (NodeSpec("uav", 0), NodeSpec("diffusion", 0), attacker):
            for services in (True, False):
                nodes.append(make_node(spec, config, "dynamic", context, services=services))
    loaded = sorted(name for name in set(sys.modules) - before
                    if name.endswith("rosidl_typesupport_c") or name.startswith("rosidl_generator_py"))
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    print("LOADED " + json.dumps(loaded))
""")


def _type_support_loaded_by_worker_nodes(warm: bool) -> list[str]:
    return _fresh_interpreter_result(TYPE_SUPPORT_SCRIPT, ["warm" if warm else "cold"], "LOADED ", timeout=300)


def test_the_zygote_loads_the_type_support_of_every_worker_node():
    """After ``warm_up_type_support`` (the zygote, before it forks), building every kind of worker node (UAV,
    diffusion, attacker; services on and off; one attacker and a pack) loads no type support module and no
    ``rosidl_generator_py``: a forked worker pays none of it. Without the warm-up the same nodes do load them."""
    assert _type_support_loaded_by_worker_nodes(warm=True) == []
    assert "rosidl_generator_py" in _type_support_loaded_by_worker_nodes(warm=False)
