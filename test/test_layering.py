"""The layering rule, checked on every import statement (module level and inside functions):

cores (``*/core``) ← nodes / engine ← ``fishuav_swarm.launch`` ← the commands (``run``, ``sweep``). A core
imports no ROS (rclpy, message packages, ``fishuav_msgs_py``) and nothing of a higher layer;
``fishuav_attacker.core`` may use ``fishuav_swarm.core``, never the other way; nodes and the engine never import
the launch layer or the commands. ``fishuav_swarm.viz`` (figures, GIF, Foxglove view, progress bar) sits beside
the nodes: the world node and the engine may use it, it never imports nodes, engine, launch or the commands.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ROS_PACKAGES = {"rclpy", "std_msgs", "nav_msgs", "geometry_msgs", "visualization_msgs", "rosgraph_msgs",
                "diagnostic_msgs", "rcl_interfaces", "builtin_interfaces", "fishuav_msgs_py", "mcap_ros2", "rosbags"}
LAUNCH = ("fishuav_swarm.launch", "fishuav_swarm.run", "fishuav_swarm.sweep", "fishuav_swarm.plot")
NODES_AND_ENGINE = ("fishuav_swarm.nodes", "fishuav_swarm.engine", "fishuav_dynamics.nodes", "fishuav_attacker.nodes")


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path, package: str | None = None) -> set[str]:
    """Every absolute module an import statement in ``path`` names (relative imports resolved against
    ``package``, by default the file's own)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    if package is None:
        package = module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else module_name(path)
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.add(".".join([*base, *([node.module] if node.module else [])]))
            elif node.module:
                names.add(node.module)
                names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def modules(pattern: str) -> list[Path]:
    return sorted(p for p in SRC.glob(pattern) if p.is_file())


def within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


CORES = modules("fishuav_*/core/*.py")


def test_there_are_cores_to_check():
    assert len(CORES) >= 25


@pytest.mark.parametrize("path", CORES, ids=lambda p: module_name(p))
def test_a_core_imports_no_ros_and_no_higher_layer(path):
    for name in imported(path):
        top = name.split(".")[0]
        assert top not in ROS_PACKAGES, f"{module_name(path)} imports {name}"
        assert not within(name, LAUNCH + NODES_AND_ENGINE), f"{module_name(path)} imports {name}"
        if top.startswith("fishuav_"):
            assert ".core" in name or name in {"fishuav_dynamics"}, f"{module_name(path)} imports {name}"


@pytest.mark.parametrize("path", modules("fishuav_swarm/core/*.py"), ids=lambda p: module_name(p))
def test_the_swarm_core_never_imports_the_attacker(path):
    assert not any(name.startswith("fishuav_attacker") for name in imported(path))


@pytest.mark.parametrize("path", [p for pattern in ("fishuav_*/nodes/*.py", "fishuav_swarm/engine/*.py")
                                  for p in modules(pattern)], ids=lambda p: module_name(p))
def test_nodes_and_the_engine_never_import_the_launch_layer(path):
    assert not any(within(name, LAUNCH) for name in imported(path)), module_name(path)


def test_the_checker_sees_a_violation(tmp_path):
    fake = tmp_path / "x.py"
    fake.write_text("import numpy as np\n\ndef f():\n    import rclpy.node\n"
                    "    from fishuav_swarm.launch.graph import run_single\n    from ..nodes import common\n")
    names = imported(fake, "fishuav_swarm.core")
    assert {"numpy", "rclpy.node", "fishuav_swarm.launch.graph", "fishuav_swarm.nodes"} <= names
    assert any(within(n, LAUNCH) for n in names) and any(within(n, NODES_AND_ENGINE) for n in names)


@pytest.mark.parametrize("path", modules("fishuav_swarm/viz/*.py"), ids=lambda p: module_name(p))
def test_viz_never_imports_nodes_engine_or_launch(path):
    for name in imported(path):
        assert not within(name, LAUNCH + NODES_AND_ENGINE), f"{module_name(path)} imports {name}"


def test_the_package_shows_its_parts():
    """Every module of fishuav_swarm lives in a part, except the commands and the run's shared formats (outputs and
    float_text, the CSV text it writes)."""
    top = {p.stem for p in modules("fishuav_swarm/*.py")} - {"__init__"}
    assert top == {"run", "sweep", "plot", "config", "outputs", "float_text", "config_docs", "algorithms_docs",
                   "obstacle_layout"}
    parts = {p.name for p in (SRC / "fishuav_swarm").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert parts == {"core", "nodes", "engine", "launch", "viz"}
    shim = (SRC / "fishuav_swarm" / "plot.py").read_text()
    assert "fishuav_swarm.viz.plot" in shim and len(shim.splitlines()) < 15
