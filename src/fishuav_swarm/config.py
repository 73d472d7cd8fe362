"""Run configuration: shared defaults, a scenario file, a user file and CLI overrides, validated.

Files are ROS 2 parameter files (``/**: ros__parameters:``), merged in this order:
``config/defaults.yaml`` → ``config/<scenario>.yaml`` → ``--config FILE`` → command-line flags.
Every key is checked against the parameter dataclasses; the first bad one raises
:class:`~fishuav_dynamics.ConfigError` naming it (the CLI turns that into exit code 2).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fishuav_attacker.core.team import AttackerTeam, check_starts_clear, team_from_config, team_to_config
from fishuav_dynamics import ConfigError, QuadrotorParams
from fishuav_dynamics.core.paramspec import deep_merge, read_ros_params_yaml
from fishuav_dynamics.core.wind import WindParams
from fishuav_swarm.core import lattice
from fishuav_swarm.core.obstacles import Obstacles, check_clear_of, obstacles_from_config, obstacles_to_config
from fishuav_swarm.core.params import AttackerParams, MissionParams, SwarmParams, WorldParams
from fishuav_swarm.core.target import TargetMotion, TargetMotionParams

THESIS_SCENARIOS = SCENARIOS = ("forage", "evade", "chase")
NOT_SCENARIOS = ("defaults",)  # config/*.yaml files that are not scenarios
# block path -> parameter class; a dotted path is a nested block (``world.wind`` = ``world: wind: ...``); parents
# come before their nested blocks
BLOCKS = {"vehicle": QuadrotorParams, "swarm": SwarmParams, "attacker": AttackerParams, "mission": MissionParams,
          "mission.target_motion": TargetMotionParams, "world": WorldParams, "world.wind": WindParams}
FIELDS = {"world.wind": "wind", "mission.target_motion": "target_motion"}  # RunConfig attribute of a nested block
# trees that are not one dataclass (named entries, ROS parameter files hold no lists of maps): path -> attribute
SUBTREES = {"world.obstacles": "obstacles", "attackers": "attackers"}


def block_attribute(block: str) -> str:
    """The :class:`RunConfig` attribute that holds ``block``."""
    return FIELDS.get(block, block)


def nested_get(tree: dict[str, Any], path: str) -> Any:
    """``tree["a"]["b"]`` for ``path = "a.b"``; None where a level is missing."""
    node: Any = tree
    for part in path.split("."):
        if not isinstance(node, dict):
            return None
        node = node.get(part)
    return node


def config_dir() -> Path:
    """The ``config/`` folder: ``$FISHUAV_CONFIG_DIR`` or the one at the repository root."""
    env = os.environ.get("FISHUAV_CONFIG_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "config"


def scenario_names() -> tuple[str, ...]:
    """Every scenario ``--scenario`` accepts: the ``config/<name>.yaml`` files (the thesis's three first)."""
    found = {p.stem for p in config_dir().glob("*.yaml")} - set(NOT_SCENARIOS)
    return tuple(name for name in THESIS_SCENARIOS if name in found) + tuple(sorted(found - set(THESIS_SCENARIOS)))


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything a run needs, validated; the same object feeds the reference engine and the nodes."""

    vehicle: QuadrotorParams
    swarm: SwarmParams
    attacker: AttackerParams
    mission: MissionParams
    wind: WindParams = dataclasses.field(default_factory=WindParams)  # world.wind (SPEC §8.4)
    target_motion: TargetMotionParams = dataclasses.field(default_factory=TargetMotionParams)  # SPEC §8.1
    world: WorldParams = dataclasses.field(default_factory=WorldParams)  # SPEC §8.2 scalars
    obstacles: Obstacles = dataclasses.field(default_factory=Obstacles.empty)  # world.obstacles (SPEC §8.2)
    attackers: AttackerTeam = dataclasses.field(default_factory=AttackerTeam)  # attackers (SPEC §8.3)

    @property
    def team(self) -> tuple[AttackerParams, ...]:
        """The K attackers that fly (SPEC §8.3): () without, (attacker,) for the thesis's one, else the entries."""
        return self.attackers.resolve(self.attacker)[1]

    @property
    def attacker_names(self) -> tuple[str, ...]:
        """The names of :attr:`team` (``attacker`` for the single attacker of the ``attacker:`` block)."""
        return self.attackers.resolve(self.attacker)[0]

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The configuration as a nested {block: {key: value}} tree (nested blocks nested)."""
        out: dict[str, Any] = {}
        for block in BLOCKS:
            values = dataclasses.asdict(getattr(self, block_attribute(block)))
            _nested_set(out, block, {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()})
        _nested_set(out, "world.obstacles", obstacles_to_config(self.obstacles))
        team = team_to_config(self.attackers)
        if team is not None:
            out["attackers"] = team
        return out

    def flat_items(self) -> list[tuple[str, Any]]:
        """Every ``block.key`` (``world.wind.mean``, ``world.obstacles.names``, ...) with its value, as ROS
        parameter names (an empty obstacle list is left out: an empty array has no ROS type)."""
        out = []
        for block in BLOCKS:
            values = dataclasses.asdict(getattr(self, block_attribute(block)))
            out.extend((f"{block}.{k}", list(v) if isinstance(v, tuple) else v) for k, v in values.items())
        if len(self.obstacles):
            out.extend(_flatten(obstacles_to_config(self.obstacles), "world.obstacles."))
        team = team_to_config(self.attackers)
        if team is not None:
            out.extend(_flatten(team, "attackers."))
        return out

    def to_ros_params_yaml(self) -> str:
        """The resolved configuration as a ROS parameter file (re-loadable with ``--config``)."""
        return yaml.safe_dump({"/**": {"ros__parameters": self.as_dict()}}, sort_keys=False)


def _nested_set(tree: dict[str, Any], path: str, values: dict[str, Any]) -> None:
    *parents, leaf = path.split(".")
    node = tree
    for part in parents:
        node = node.setdefault(part, {})
    node.setdefault(leaf, {}).update(values)


def _flatten(tree: dict[str, Any], prefix: str) -> list[tuple[str, Any]]:
    out = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out.extend(_flatten(value, f"{prefix}{key}."))
        else:
            out.append((f"{prefix}{key}", list(value) if isinstance(value, tuple) else value))
    return out


def _block_body(values: dict[str, Any], block: str) -> dict[str, Any]:
    """The keys of ``block`` in ``values`` without its nested blocks and subtrees."""
    body = nested_get(values, block) or {}
    if not isinstance(body, dict):
        raise ConfigError(block, "expected a mapping of parameters")
    return {k: v for k, v in body.items() if f"{block}.{k}" not in BLOCKS and f"{block}.{k}" not in SUBTREES}


def build_config(values: dict[str, Any]) -> RunConfig:
    """Validate a nested mapping {block: {key: value}} into a :class:`RunConfig`."""
    _check_known(values, "")
    parts: dict[str, Any] = {block_attribute(block): cls.from_mapping(_block_body(values, block), block)
                             for block, cls in BLOCKS.items()}
    parts["obstacles"] = obstacles_from_config(nested_get(values, "world.obstacles"), "world.obstacles")
    parts["attackers"] = team_from_config(values.get("attackers"), parts["attacker"])
    config = RunConfig(**parts)
    if len(config.attackers) and config.attacker.enabled:  # SPEC §8.3: no entry starts on a UAV
        check_starts_clear(config.attacker_names, config.team, lattice.initial_positions(
            config.swarm.n, config.swarm.ideal_distance, config.swarm.lattice_jitter, config.mission.seed))
    if config.swarm.liar >= config.swarm.n:
        raise ConfigError("swarm.liar", f"{config.swarm.liar} is not an agent id (0..{config.swarm.n - 1}, or -1)")
    if config.swarm.sensing_range <= 2 * config.swarm.attacker_radius:
        raise ConfigError("swarm.sensing_range", "must exceed 2 * attacker_radius (SPEC §3.5)")
    if len(config.obstacles):  # SPEC §8.2: every start and the target clear of every obstacle by r_b + margin
        margin = config.world.body_radius + config.world.obstacle_margin
        swarm, mission = config.swarm, config.mission
        starts = lattice.initial_positions(swarm.n, swarm.ideal_distance, swarm.lattice_jitter, mission.seed)
        check_clear_of(config.obstacles, starts, margin, "the start lattice")
        start_target = TargetMotion(config.target_motion, np.asarray(mission.target, dtype=float), mission.seed,
                                    swarm.dt).position(0)
        check_clear_of(config.obstacles, start_target[None], margin, "the target (mission.target)")
        for name, member in zip(config.attacker_names, config.team, strict=True):
            where = "attacker.start" if not len(config.attackers) else f"attackers.{name}.start"
            check_clear_of(config.obstacles, np.asarray(member.start, dtype=float)[None], margin,
                           f"the attacker's start ({where})")
    if config.wind.enabled and config.vehicle.linear_drag <= 0.0:
        raise ConfigError("vehicle.linear_drag", "world.wind acts on the vehicles through drag -k_D (v - w) "
                          "(SPEC §8.4): set vehicle.linear_drag > 0 (e.g. 0.1 N s/m) or remove the wind")
    return config


def check_vehicle_kind(config: RunConfig, vehicle_kind: str) -> None:
    """Refuse what a vehicle kind cannot fly: a kinematic point (4.8) has no drag, so no wind (SPEC §8.4)."""
    if vehicle_kind == "kinematic" and config.wind.enabled:
        raise ConfigError("world.wind", "wind needs dynamic vehicles (--vehicle dynamic); the kinematic model "
                          "(4.8) flies its command exactly")


def _check_known(values: dict[str, Any], prefix: str) -> None:
    """Unknown blocks fail, naming the first; a group of nested blocks is checked one level down (a block's own
    keys are checked by its dataclass, a subtree's by its parser)."""
    paths = (*BLOCKS, *SUBTREES)
    here = {b[len(prefix):].split(".")[0] for b in paths if b.startswith(prefix)}
    unknown = sorted(set(values) - here)
    if unknown:
        known = sorted(b for b in paths if b.startswith(prefix))
        raise ConfigError(f"{prefix}{unknown[0]}", f"unknown block (known: {', '.join(known)})")
    for key, body in values.items():
        path = f"{prefix}{key}"
        if path in SUBTREES:
            continue
        if not isinstance(body, dict):
            raise ConfigError(path, "expected a mapping of " + ("parameters" if path in BLOCKS else "blocks"))
        if path in BLOCKS:
            _check_known({k: v for k, v in body.items() if f"{path}.{k}" in BLOCKS or f"{path}.{k}" in SUBTREES},
                         f"{path}.")
        else:
            _check_known(body, f"{path}.")


def merge_layer(merged: dict[str, Any], layer: dict[str, Any]) -> dict[str, Any]:
    """Merge one configuration layer over the ones below; a layer that lists ``attackers.names`` defines the whole
    team (the entries of the layers below are dropped: a team is one unit, SPEC §8.3)."""
    team = layer.get("attackers") if isinstance(layer, dict) else None
    if isinstance(team, dict) and "names" in team:
        merged.pop("attackers", None)
    return deep_merge(merged, layer)


def load_config(scenario: str | None = None, config_file: str | Path | None = None,
                overrides: dict[str, dict[str, Any]] | None = None) -> RunConfig:
    """Merge defaults, the scenario's file, an optional user file and overrides; validate."""
    merged = read_ros_params_yaml(config_dir() / "defaults.yaml")
    user = read_ros_params_yaml(config_file) if config_file else {}
    chosen = scenario or (user.get("mission") or {}).get("scenario") or merged["mission"]["scenario"]
    names = scenario_names()
    if chosen not in names:
        raise ConfigError("mission.scenario", f"{chosen!r} is not one of {', '.join(names)}")
    for layer in (read_ros_params_yaml(config_dir() / f"{chosen}.yaml"), user, overrides or {}):
        merge_layer(merged, layer)
    merged.setdefault("mission", {})["scenario"] = chosen
    return build_config(merged)
