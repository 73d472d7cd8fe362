"""Swarm, attacker and mission parameters, SPEC §3–§5 (frozen, validated, YAML-loadable).

Field names are exactly the keys of the ``swarm:``, ``attacker:`` and ``mission:`` blocks of
``config/defaults.yaml``; defaults are the same values. Ranges live in the field metadata (:func:`param`);
rules that tie two fields together are checked in ``__post_init__`` and name the offending field.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from fishuav_dynamics.core.paramspec import ConfigBlock, ConfigError, param

COMBINATION_RULES = ("metropolis", "uniform", "relative_degree")
SCENARIOS = ("forage", "evade", "chase")  # the thesis's three; config/*.yaml holds every scenario
END_TESTS = ("forage", "evade")
ATTACKER_TACTICS = ("nearest", "split", "intercept")  # SPEC §8.3 (fishuav_attacker.core.chase)



@dataclasses.dataclass(frozen=True)
class SwarmParams(ConfigBlock):
    """Network, estimation and motion-rule constants of the fleet (SPEC §3–§5, thesis Table 5.2)."""

    BLOCK: ClassVar[str] = "swarm"

    n: int = param(27, doc="number of UAVs N", low=1)
    dt: float = param(0.2, unit="s", doc="network step / command hold Δt", low=0.0, low_open=True)
    ideal_distance: float = param(6.0, unit="m", doc="r, ideal spacing (4.17)", low=0.0, low_open=True)
    comm_range: float = param(9.0, unit="m", doc="R, link and edge-test range (SPEC §3.5)",
                              low=0.0, low_open=True)
    sensing_range: float = param(30.0, unit="m", doc="R_s, reunion and guard sensing range (SPEC §3.5)",
                                 low=0.0, low_open=True)
    max_neighbors: int = param(3, doc="N_max, links per node in the diffusion graph", low=1)
    step_size: float = param(0.5, doc="mu, ATC adaptation step for w^f, w^p (4.30)", low=0.0, high=1.0,
                             low_open=True)
    global_velocity_step: float = param(0.5, doc="mu_v, ATC step for v^g (4.33)", low=0.0, high=1.0,
                                        low_open=True)
    combination_rule: str = param("metropolis", doc="combination weights a_lk (SPEC §3.4)",
                                  choices=COMBINATION_RULES)
    alpha: float = param(1.0, unit="m/s", doc="weight of v^a (4.24)", low=0.0)
    beta: float = param(2.0, unit="m/s", doc="weight of v^b (4.24)", low=0.0)
    gamma: float = param(2.0, unit="1/s", doc="weight of delta (4.24)", low=0.0)
    lambda_: float = param(0.5, doc="lambda, share of v^a/v^b against v^g (4.24)", low=0.0, high=1.0)
    v_max: float = param(2.0, unit="m/s", doc="UAV speed limit (SPEC §5)", low=0.0, low_open=True)
    arrival_radius: float = param(5.0, unit="m", doc="r_arr, Zone-I slow-down radius (SPEC §4.1)", low=0.0)
    attacker_radius: float = param(10.0, unit="m", doc="r_p, danger radius (4.12)", low=0.0, low_open=True)
    sigma_direction: float = param(0.05, doc="sigma_u, direction noise std (SPEC §3.1)", low=0.0)
    sigma_range: float = param(0.5, unit="m", doc="sigma_d, range noise std (SPEC §3.1)", low=0.0)
    separation_guard: bool = param(True, doc="SPEC §4.5b separation guard on/off")
    separation_radius: float = param(4.0, unit="m", doc="r_safe of the separation guard", low=0.0,
                                     low_open=True)
    separation_gain: float = param(1.5, unit="1/s", doc="k_sep of the separation guard", low=0.0)
    separation_horizon: float = param(1.0, unit="s", doc="tau, prediction horizon of the guard", low=0.0)
    lattice_jitter: float = param(0.3, unit="m", doc="std of the initial lattice jitter (SPEC §5)", low=0.0)
    resilient_combine: bool = param(False, doc="gate neighbours' target/attacker intermediates (atc.gated_neighbors)")
    resilience_gate: float = param(3.0, doc="gate of the resilient combine, in measurement spreads sigma_s",
                                   low=0.0, low_open=True)
    liar: int = param(-1, doc="agent that broadcasts false target/attacker estimates (-1: none)", low=-1)
    liar_offset: tuple[float, float, float] = param((40.0, -40.0, 0.0), unit="m",
                                                    doc="what the liar adds to the psi it broadcasts", length=3)
    drop_rate: float = param(0.0, doc="probability that one ATC exchange l -> k is lost in a step (radio model)",
                             low=0.0, high=0.95)
    target_estimator: str = param("position", doc="target estimator (SPEC §8.1): position (thesis) or "
                                  "constant_velocity (diffusion alpha-beta filter, psi^u in the exchange, pursuit "
                                  "feed-forward)", choices=("position", "constant_velocity"))
    target_velocity_gain: float = param(0.05, doc="kappa of the constant_velocity estimator (SPEC §8.1; measured "
                                        "best for mu = 0.5, Benedict-Bordner mu^2/(2 - mu) = 1/6 tracks noisier)",
                                        low=0.0, high=4.0, low_open=True)
    target_feedforward: bool = param(True, doc="constant_velocity: add u^f / alpha to the Zone-I pursuit "
                                     "(SPEC §8.1)")

    def __post_init__(self) -> None:
        if self.comm_range <= self.ideal_distance:
            raise ConfigError("swarm.comm_range", f"must exceed ideal_distance r = {self.ideal_distance} m, "
                              "else nodes at the ideal spacing have no links (SPEC §3.5)")
        if self.sensing_range <= 2.0 * self.attacker_radius:
            raise ConfigError("swarm.sensing_range", f"must exceed 2 attacker_radius = "
                              f"{2.0 * self.attacker_radius} m, the gap Zone-IV flight opens (SPEC §3.5)")
        if self.sensing_range < self.comm_range:
            raise ConfigError("swarm.sensing_range", f"must be at least comm_range = {self.comm_range} m")
        tracking = self.target_estimator == "constant_velocity"
        if tracking and not 4.0 - 2.0 * self.step_size - self.target_velocity_gain > 0:
            raise ConfigError("swarm.target_velocity_gain", f"{self.target_velocity_gain} with step_size "
                              f"{self.step_size} makes the alpha-beta filter unstable (needs 4 - 2 mu - kappa > 0)")




@dataclasses.dataclass(frozen=True)
class AttackerParams(ConfigBlock):
    """The attacker of SPEC §4.6 (thesis (4.34)–(4.36))."""

    BLOCK: ClassVar[str] = "attacker"

    enabled: bool = param(True, doc="whether the scenario has an attacker")
    start: tuple[float, float, float] = param((5.0, 5.0, 5.0), unit="m", doc="initial position, world ENU",
                                              length=3)
    speed_ratio: float = param(0.8, doc="c, attacker speed = c v_max (SPEC §4.6)", low=0.0, low_open=True)
    step_size: float = param(0.5, doc="nu, adaptation step of the target estimate (4.35)", low=0.0,
                             high=1.0, low_open=True)
    capture_radius: float = param(1.0, unit="m", doc="r_cap, capture distance (SPEC §4.6)", low=0.0,
                                  low_open=True)
    capture_by_segment: bool = param(False, doc="also catch by closest approach within the step (SPEC §4.6)")
    tactic: str = param("nearest", doc="chasing tactic (SPEC §8.3): nearest (thesis), split (greedy assignment: "
                        "attackers chase different UAVs) or intercept (aim where the chased UAV will be)",
                        choices=ATTACKER_TACTICS)
    prediction_horizon: float = param(5.0, unit="s", doc="intercept: the longest look-ahead tau of the aim point "
                                      "w^n + tau u^n (tau = distance / own speed, capped here)", low=0.0)
    velocity_gain: float = param(0.05, doc="intercept: kappa of the alpha-beta track of the chased UAV (u^n), as "
                                 "swarm.target_velocity_gain (SPEC §8.1)", low=0.0, high=1.0, low_open=True)




@dataclasses.dataclass(frozen=True)
class MissionParams(ConfigBlock):
    """Scenario, target and run limits (SPEC §5)."""

    BLOCK: ClassVar[str] = "mission"

    scenario: str = param("evade", doc="scenario name: the file config/<name>.yaml merged over the defaults "
                          "(forage = S1, evade = S2, chase = S3, and the extensions)")
    end_test: str = param("evade", doc="end test (SPEC §5): forage (centroid within r_arr and all within 1.5 r_p of "
                          "the target) or evade (the survivors' centroid within 1.5 r_p)", choices=END_TESTS)
    target: tuple[float, float, float] = param((50.0, 50.0, 50.0), unit="m", doc="food w^f, world ENU",
                                               length=3)
    max_time: float = param(300.0, unit="s", doc="T_max (SPEC §5)", low=0.0, low_open=True)
    seed: int = param(7, doc="seed of every random stream of the run", low=0)




@dataclasses.dataclass(frozen=True)
class WorldParams(ConfigBlock):
    """The environment's scalars (SPEC §8.2); the obstacles themselves are ``world.obstacles``, the wind
    ``world.wind``."""

    BLOCK: ClassVar[str] = "world"

    body_radius: float = param(0.3, unit="m", doc="r_b, a UAV's radius against obstacles (SPEC §8.2)", low=0.0,
                               low_open=True, high=10.0)
    obstacle_range: float = param(10.0, unit="m", doc="R_o, obstacles within this clearance are sensed", low=0.0,
                                  low_open=True)
    obstacle_influence: float = param(4.0, unit="m", doc="d_o, repulsion acts below this predicted clearance",
                                      low=0.0, low_open=True)
    obstacle_gain: float = param(1.5, unit="1/s", doc="k_o, gain of the obstacle repulsion", low=0.0)
    obstacle_horizon: float = param(1.0, unit="s", doc="tau_o, prediction horizon x + tau_o v", low=0.0)
    obstacle_standoff: float = param(1.0, unit="m", doc="c_min, the clearance the avoidance keeps (velocity floor "
                                     "of the revised SPEC §8.2 rule, fishuav_swarm.core.obstacles)", low=0.0)
    obstacle_margin: float = param(1.0, unit="m", doc="start positions and the target must clear every obstacle "
                                   "by body_radius + this (SPEC §8.2 validation)", low=0.0)
    occlusion: bool = param(False, doc="line of sight: radio links, proximity readings and target/attacker "
                            "measurements crossing an obstacle are lost (SPEC §8.2)")
