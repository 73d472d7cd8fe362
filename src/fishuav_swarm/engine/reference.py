"""In-process synchronous reference engine: SPEC §4.7 step by step, the oracle of the ROS graph.

It calls exactly the per-agent cores the ROS nodes call (``fishuav_swarm.core.agent``), batched over
the alive agents in ascending id, the shared world model (``fishuav_swarm.core.world``), the attacker
core, and the vehicle stepping function ``VehicleBatch.hold`` (dynamic) or (4.8) (kinematic).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from fishuav_attacker.core import chase
from fishuav_dynamics import KinematicBatch, VehicleBatch
from fishuav_dynamics.core.wind import WindModel
from fishuav_msgs_py.codecs import odometry_velocity
from fishuav_msgs_py.interrupt import DeferredSignals
from fishuav_swarm.config import RunConfig, check_vehicle_kind
from fishuav_swarm.core import agent, graph, lattice, rng, target, world
from fishuav_swarm.outputs import RunWriter, fork_is_safe
from fishuav_swarm.viz.progress import Progress

VEHICLE_KINDS = ("dynamic", "kinematic")
CSV_PROCESS_ENV = "FISHUAV_CSV_PROCESS"  # "1" / "0": CSVs formatted in a child process or not, whatever N
CSV_PROCESS_MIN_AGENTS = 200  # from this N the CSVs are formatted in a child process (see csv_process)
SHAPE_KEYS = ("order", "polarisation", "union", "safety")  # summary.json swarm_shape: time means of these columns


@dataclasses.dataclass
class StepRecord:
    """The fleet at the start of step i and what it decided (for CSV rows, metrics and tests)."""

    step: int
    t: float
    ids: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    commands: np.ndarray
    zone: np.ndarray
    w_food: np.ndarray
    w_attacker: np.ndarray  # (B, K, 3) every UAV's estimate of each attacker
    attacker_position: np.ndarray | None  # (K, 3) the attackers at step i; None without
    attacker_velocity: np.ndarray | None  # (K, 3)
    metrics: dict[str, float]
    adjacency: np.ndarray | None = None
    target: np.ndarray | None = None  # (3,) the food's true position at step i (SPEC §8.1)
    links: tuple[np.ndarray, np.ndarray] | None = None  # the graph's links (i < j, row-major): upper_links(adjacency)

    def edges(self) -> np.ndarray | None:
        """(E, 2) the graph's links as the bag draws them (``engine.bag._edges`` of the adjacency); None: unknown."""
        return None if self.links is None else np.stack(self.links, axis=1)


class ReferenceEngine:
    """The whole mission in one process; :meth:`step` advances one Δt."""

    def __init__(self, config: RunConfig, vehicle: str = "dynamic") -> None:
        if vehicle not in VEHICLE_KINDS:
            raise ValueError(f"vehicle must be one of {VEHICLE_KINDS}, got {vehicle!r}")
        check_vehicle_kind(config, vehicle)
        self.config = config
        self.vehicle_kind = vehicle
        swarm, mission = config.swarm, config.mission
        self.n = swarm.n
        # SPEC §8.1: the food's truth at every step (static: mission.target, the thesis)
        self.target_motion = target.TargetMotion(config.target_motion, np.asarray(mission.target, dtype=float),
                                                 mission.seed, swarm.dt)
        self.team = config.team  # SPEC §8.3: the K attackers (K = 1: the thesis's attacker block)
        self.k = len(self.team)
        self.has_attacker = self.k > 0
        start = lattice.initial_positions(swarm.n, swarm.ideal_distance, swarm.lattice_jitter, mission.seed)
        self.alive = np.ones(swarm.n, dtype=bool)
        self.positions = start.copy()  # (N, 3) world ENU, truth (rows of dead agents frozen)
        self.velocities = np.zeros((swarm.n, 3))
        vehicle_class = VehicleBatch if vehicle == "dynamic" else KinematicBatch
        self.vehicles = vehicle_class.hover(config.vehicle, start)
        self.memory = agent.AgentMemory.initial(swarm.n, self.k)  # rows = alive agents in id order
        self.generators = world.sensor_generators(mission.seed, swarm.n)
        self.radio = world.radio_generators(mission.seed, swarm.n)
        self.attackers = [chase.AttackerState.initial(np.asarray(m.start, dtype=float)) for m in self.team]
        self.attacker_generators = [rng.agent_generator(mission.seed, rng.attacker_stream_id(j), rng.SENSOR)
                                    for j in range(self.k)]
        self.step_index = 0
        self.captures: list[dict[str, float]] = []
        self.capture_attackers: list[int] = []  # which attacker made each capture (SPEC §8.3)
        self.integrator_steps = 0
        # SPEC §8.4: the air of every hold interval, the same function of (seed, id, interval) as in the UAV nodes
        self.wind = (WindModel(config.wind, mission.seed, config.vehicle.integrator_step, swarm.dt)
                     if config.wind.enabled else None)
        self.last_commands = np.full((swarm.n, 3), np.nan)  # each agent's command over the last Δt (by id)
        self.obstacles = config.obstacles if len(config.obstacles) else None  # SPEC §8.2
        self.collisions: list[dict[str, float]] = []  # UAV-steps inside an obstacle (agent, t)
        self.occluders = self.obstacles if config.world.occlusion else None  # line of sight (SPEC §8.2)
        self.pair_buffers = graph.PairBuffers()  # perceive's reused memory (sensed rows, scratch)

    @property
    def attacker_positions(self) -> np.ndarray | None:
        """(K, 3) the attackers now; None without."""
        return np.array([a.position for a in self.attackers]) if self.k else None

    @property
    def attacker_velocities(self) -> np.ndarray | None:
        """(K, 3) the velocities the attackers flew into their positions with; None without."""
        return np.array([a.velocity for a in self.attackers]) if self.k else None

    @property
    def target(self) -> np.ndarray:
        """The food's true position now, w⁰(t_i) (SPEC §8.1)."""
        return self.target_motion.position(self.step_index)

    @property
    def t(self) -> float:
        return self.step_index * self.config.swarm.dt

    @property
    def alive_ids(self) -> np.ndarray:
        return np.flatnonzero(self.alive)

    def reached(self) -> bool:
        ids = self.alive_ids
        return world.mission_reached(self.config.mission.end_test, self.positions[ids], self.target,
                                     self.config.swarm.arrival_radius, self.config.swarm.attacker_radius)

    def step(self) -> StepRecord:
        """SPEC §4.7: measure, graph, ATC, v^g, motion rules, attacker, move, captures."""
        swarm = self.config.swarm
        ids = self.alive_ids
        positions, velocities = self.positions[ids], self.velocities[ids]
        close_radius = 2.0 * float(self.config.attacker.capture_radius)  # the metrics' safety pairs
        view = world.drop_exchanges(world.perceive(ids, positions, swarm, self.occluders, close_radius,
                                                   self.pair_buffers), self.radio, swarm.drop_rate)
        noise = world.draw_fleet_noise(self.generators, ids, self.k)
        attacker_now = self.attacker_positions
        target_now, target_velocity = self.target_motion.state(self.step_index)
        observation = agent.make_observation(positions, velocities, view.degrees, target_now, attacker_now,
                                             noise, swarm, world.line_of_sight(positions, target_now, self.occluders),
                                             world.lines_of_sight(positions, attacker_now, self.occluders))
        payloads = agent.adapt_phase(self.memory, observation, swarm)
        neighbors = agent.gather_payloads(agent.broadcast_payload(payloads, ids, swarm), view.neighbor_rows)
        sensed = agent.gather_sensed(ids, positions, velocities, view.sensed_rows, view.sensed_mask)
        self.memory, commands = agent.decide_phase(self.memory, observation, payloads, neighbors,
                                                   view.neighbor_mask, sensed, swarm, self.obstacles, self.config.world)
        memory = self.memory
        row = world.step_metrics(positions, velocities, view.adjacency, memory.zone, memory.w_food,
                                 memory.w_food_noncoop, memory.w_attacker if self.has_attacker else None,
                                 memory.w_attacker_noncoop if self.has_attacker else None, target_now,
                                 attacker_now, commands_flown=self.last_commands[ids],
                                 wind=self.fleet_wind(self.step_index),
                                 target_velocity=target_velocity if self.config.target_motion.moving else None,
                                 obstacles=self.obstacles, body_radius=self.config.world.body_radius,
                                 capture_radius=self.config.attacker.capture_radius, pairs=view.pairs)
        self.collisions += [{"agent": k, "t": self.t}
                            for k in world.colliding_ids(ids, positions, self.obstacles, self.config.world.body_radius)]
        record = StepRecord(step=self.step_index, t=self.t, ids=ids, positions=positions.copy(),
                            velocities=velocities.copy(), commands=commands.copy(), zone=memory.zone.copy(),
                            w_food=memory.w_food.copy(), w_attacker=memory.w_attacker.copy(),
                            attacker_position=attacker_now, attacker_velocity=self.attacker_velocities,
                            metrics=row, adjacency=view.adjacency, target=target_now,
                            links=None if view.pairs is None else view.pairs.links)
        # 6. attackers from the state at i (SPEC §8.3: targets by tactic, then §4.6 each)
        if self.has_attacker:
            noises = (np.array([rng.draw_bearing_noise(g) for g in self.attacker_generators]) if len(ids)
                      else np.zeros((self.k, rng.BEARING_SIZE)))
            self.attackers = chase.pack_step(self.attackers, positions, ids, noises, self.team, swarm,
                                             self.obstacles, self.config.world)
        # 7. move the UAVs
        self._move(ids, commands)
        self.step_index += 1
        # 8. captures
        if self.has_attacker and len(ids):
            by = chase.capturing_attacker(positions, self.positions[ids], attacker_now, self.attacker_positions,
                                          self.team)
            caught = by >= 0
            if caught.any():
                for row_index in np.flatnonzero(caught):
                    self.captures.append({"agent": int(ids[row_index]), "t": self.t})
                    self.capture_attackers.append(int(by[row_index]))
                self.alive[ids[caught]] = False
                self.memory = agent.take_rows(self.memory, np.flatnonzero(~caught))
        return record

    def _move(self, ids: np.ndarray, commands: np.ndarray) -> None:
        """SPEC §4.7 step 7 with the vehicles' own stepping function; velocities as odometry reports them.

        While no agent is lost the fleet flies in place; afterwards the alive rows fly as a taken sub-batch.
        """
        whole_fleet = len(ids) == self.n  # alive ids are ascending and unique: all of them
        sub = self.vehicles if whole_fleet else self.vehicles.take(ids)
        if self.wind is not None:
            sub.hold(commands, self.config.swarm.dt, self.wind.interval(self.step_index, ids))
        else:
            sub.hold(commands, self.config.swarm.dt)
        self.last_commands[ids] = commands
        if not whole_fleet:
            self.vehicles.put(ids, sub)
        self.integrator_steps += len(ids) * sub.steps_for(self.config.swarm.dt)
        state = sub.world(body_rates=False)
        self.positions[ids] = state["position"]
        self.velocities[ids] = odometry_velocity(state["velocity"], state["euler"])

    def fleet_wind(self, step: int) -> np.ndarray | None:
        """The fleet-wide wind (mean + gusts, ENU) averaged over hold interval ``step``; None in still air."""
        return None if self.wind is None else self.wind.fleet_interval(step).mean(axis=0)

    def saturation_fraction(self) -> float:
        if not isinstance(self.vehicles, VehicleBatch) or self.integrator_steps == 0:
            return 0.0
        return float(self.vehicles.saturated_steps.sum() / self.integrator_steps)


def _finite_or_none(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def time_mean(rows: list[dict[str, float]], key: str) -> float | None:
    values = [m[key] for m in rows if key in m and math.isfinite(m[key])]
    return float(np.mean(values)) if values else None


def wind_summary(config: RunConfig, metrics_rows: list[dict[str, float]]) -> dict[str, Any] | None:
    """summary.json ``wind``: the configured field and the fleet wind's time mean (None in still air)."""
    if not config.wind.enabled:
        return None
    mean = [time_mean(metrics_rows, f"wind_{axis}") for axis in "xyz"]
    speed = (float(np.mean([math.hypot(m["wind_x"], m["wind_y"], m["wind_z"]) for m in metrics_rows
                            if "wind_x" in m])) if any("wind_x" in m for m in metrics_rows) else None)
    return {"mean_m_s": mean, "mean_speed_m_s": speed, "configured_mean_m_s": list(config.wind.mean),
            "gust_std_m_s": config.wind.gust_std, "turbulence_std_m_s": config.wind.turbulence_std,
            "linear_drag_n_s_m": config.vehicle.linear_drag}


def summarize(config: RunConfig, *, engine_name: str, vehicle: str, metrics_rows: list[dict[str, float]],
              sim_time: float, wall: float, reach_time: float | None, captures: list[dict[str, float]],
              survivors: int, steps: int, interrupted: bool, saturation_fraction: float | None,
              lost_agents: list[dict[str, Any]] | None = None,
              collisions: list[dict[str, float]] | None = None,
              capture_attackers: list[int] | None = None) -> dict:
    """The summary.json document (keys documented in the README); one function for every engine.

    ``capture_attackers``: the attacker of each of ``captures`` (SPEC §8.3; None: attacker 0 made them all).
    """
    msd_attacker = None
    if config.team:
        msd_attacker = {"diffusion": time_mean(metrics_rows, "msd_attacker_diffusion"),
                        "noncooperative": time_mean(metrics_rows, "msd_attacker_noncooperative")}
    separations = [m["min_separation"] for m in metrics_rows if math.isfinite(m["min_separation"])]
    return {
        "scenario": config.mission.scenario, "engine": engine_name, "n": config.swarm.n,
        "seed": config.mission.seed, "vehicle": vehicle, "sim_time_s": sim_time, "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "reached": reach_time is not None, "reach_time_s": reach_time,
        "captured": [c["agent"] for c in captures], "captures": captures,
        "min_separation_m": _finite_or_none(min(separations)) if separations else None,
        "msd": {"target": {"diffusion": time_mean(metrics_rows, "msd_target_diffusion"),
                           "noncooperative": time_mean(metrics_rows, "msd_target_noncooperative")},
                "attacker": msd_attacker},
        "saturation_fraction": saturation_fraction,
        "mean_speed_m_s": time_mean(metrics_rows, "mean_speed"),
        "velocity_tracking_rms_m_s": time_mean(metrics_rows, "velocity_tracking_rms"),
        "wind": wind_summary(config, metrics_rows),
        "obstacle_collisions": world.collision_summary(collisions or [], config.obstacles),
        "min_clearance_m": _finite_or_none(min((m["min_clearance"] for m in metrics_rows if "min_clearance" in m),
                                               default=math.nan)),
        "target_motion": None if not config.target_motion.moving else {
            "kind": config.target_motion.kind, "estimator": config.swarm.target_estimator,
            "tracking_lag_m": time_mean(metrics_rows, "tracking_lag"),
            "mean_centroid_distance_m": time_mean(metrics_rows, "centroid_to_target")},
        "lost_agents": lost_agents or [], "interrupted": interrupted, "steps": steps, "survivors": survivors,
        "swarm_shape": {key: time_mean(metrics_rows, key) for key in SHAPE_KEYS},
        "attackers": attacker_summary(config, metrics_rows, captures, capture_attackers),
    }


def attacker_summary(config: RunConfig, metrics_rows: list[dict[str, float]], captures: list[dict[str, float]],
                     capture_attackers: list[int] | None) -> list[dict[str, Any]] | None:
    """summary.json ``attackers`` (SPEC §8.3): per attacker its name, tactic, speed ratio, captures (count, ids,
    times) and attacker-estimate MSD time means; None without attackers."""
    if not config.team:
        return None
    by = capture_attackers if capture_attackers is not None else [0] * len(captures)
    out = []
    for j, (name, member) in enumerate(zip(config.attacker_names, config.team, strict=True)):
        mine = [c for c, a in zip(captures, by, strict=True) if a == j]
        key = "msd_attacker" if len(config.team) == 1 else f"msd_attacker_{j}"
        out.append({"name": name, "tactic": member.tactic, "speed_ratio": member.speed_ratio,
                    "start": list(member.start), "captures": len(mine), "captured": [c["agent"] for c in mine],
                    "capture_times_s": [c["t"] for c in mine],
                    "msd": {"diffusion": time_mean(metrics_rows, f"{key}_diffusion"),
                            "noncooperative": time_mean(metrics_rows, f"{key}_noncooperative")}})
    return out


def _bag_state(engine: ReferenceEngine, bag, attacker_velocity: np.ndarray | None) -> None:
    """The alive UAVs' true state (as a UAV node encodes it) and the attackers' to the bag: the vehicles' raw
    rows, whose ``world()`` the bag computes (in its own process if it has one)."""
    ids = engine.alive_ids
    attacker = (engine.attacker_positions, attacker_velocity) if engine.has_attacker else None
    bag.write_vehicles(engine.t, ids, engine.vehicles.world_rows(ids), attacker)


def _bag_state_oracle(engine: ReferenceEngine, bag, attacker_velocity: np.ndarray | None) -> None:
    """:func:`_bag_state` as before: ``world()`` of the taken vehicles in the engine's process."""
    ids = engine.alive_ids
    attacker = (engine.attacker_positions, attacker_velocity) if engine.has_attacker else None
    bag.write_state(engine.t, ids, engine.vehicles.take(ids).world(), attacker)


def _step_and_record(engine: ReferenceEngine, writer: RunWriter | None, bag, progress: Progress | None,
                     metrics_rows: list[dict[str, float]]) -> None:
    """One step of :func:`run_reference` with its outputs: metrics row, CSV rows, bag messages, progress line."""
    record_ = engine.step()
    metrics_rows.append(record_.metrics)
    if writer:
        _write_record(writer, record_, capture_counts(engine.capture_attackers, engine.k))
    if bag:
        bag.write_decisions(record_.t, record_.ids, record_.commands, record_.positions, record_.zone,
                            record_.adjacency, record_.w_food,
                            record_.w_attacker if engine.has_attacker else None, record_.attacker_position,
                            engine.fleet_wind(record_.step), record_.target, edges=record_.edges())
        _bag_state(engine, bag, engine.attacker_velocities)
    if progress:
        progress.update(engine.t, {z: int(record_.metrics[f"zone_{z}"]) for z in (1, 2, 3, 4)},
                        len(engine.captures), int(engine.alive.sum()))


def run_reference(config: RunConfig, *, vehicle: str = "dynamic", duration: float | None = None,
                  out_dir: str | Path | None = None, show_progress: bool = True, record: bool = True) -> dict:
    """Fly until the end test or ``duration`` (default T_max); stream outputs to ``out_dir`` if given.

    With ``record`` (and an ``out_dir``) the run also leaves ``<out_dir>/bag``, a rosbag2 MCAP bag of the
    topics a ROS run would carry (see :mod:`fishuav_swarm.engine.bag`).
    """
    engine = ReferenceEngine(config, vehicle)
    duration = config.mission.max_time if duration is None else duration
    n_steps = int(math.ceil(duration / config.swarm.dt - 1e-9))
    writer = (RunWriter(Path(out_dir), attackers=engine.k, process=csv_process(len(engine.alive)))
              if out_dir is not None else None)
    if writer:
        writer.write_config(config.to_ros_params_yaml())
    progress = Progress(duration) if show_progress else None
    metrics_rows: list[dict[str, float]] = []
    reach_time, interrupted = None, False
    bag = None
    if writer and record:
        from fishuav_swarm.engine.bag_process import open_engine_bag  # noqa: PLC0415 (message types: recording)

        bag = open_engine_bag(Path(out_dir) / "bag", config.swarm.attacker_radius, config.mission.target,
                              obstacles=engine.obstacles, fleet=len(engine.alive))
        _bag_state(engine, bag, engine.attacker_velocities)
    threads = _one_vehicle_thread(bag)
    start = time.perf_counter()
    try:
        with DeferredSignals() as signals:  # Ctrl-C / SIGTERM between steps, never inside one (numba kernels)
            for _ in range(n_steps):
                with signals.holding():
                    _step_and_record(engine, writer, bag, progress, metrics_rows)
                if engine.reached():
                    reach_time = engine.t
                    break
                if not engine.alive.any():
                    break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall = time.perf_counter() - start
        if progress:
            progress.close()
        summary = summarize(config, engine_name="reference", vehicle=vehicle, metrics_rows=metrics_rows,
                            sim_time=engine.t, wall=wall, reach_time=reach_time, captures=engine.captures,
                            survivors=int(engine.alive.sum()), steps=engine.step_index, interrupted=interrupted,
                            saturation_fraction=engine.saturation_fraction() if vehicle == "dynamic" else None,
                            collisions=engine.collisions, capture_attackers=engine.capture_attackers)
        if writer:
            writer.write_summary(summary)
            writer.close()
        if threads is not None:
            import numba  # noqa: PLC0415

            numba.set_num_threads(threads)
        if bag:
            bag.close()
    return summary


def _one_vehicle_thread(bag: Any) -> int | None:
    """While a child process writes the bag, the vehicle hold runs on one numba thread: on two cores its two
    threads and the child contend (evade N = 27 with outputs, 3 alternating pairs: loop 3.98–4.49 s on one thread
    against 4.65–5.61 s on two). Returns the previous count to restore (None: unchanged). Results do not depend on
    the thread count (each vehicle is its own iteration; ``test_output_processes`` compares the CSVs)."""
    from fishuav_swarm.engine.bag_process import EngineBagProcess  # noqa: PLC0415

    if not isinstance(bag, EngineBagProcess):
        return None
    import numba  # noqa: PLC0415

    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    return previous


def csv_process(n: int) -> bool:
    """Whether a run of ``n`` UAVs formats its CSVs in a child process (``RunWriter(process=True)``): from
    ``CSV_PROCESS_MIN_AGENTS`` UAVs where forking is safe; ``FISHUAV_CSV_PROCESS=1`` / ``0`` decides instead."""
    choice = os.environ.get(CSV_PROCESS_ENV, "").strip()
    if choice in ("0", "1"):
        return choice == "1"
    return n >= CSV_PROCESS_MIN_AGENTS and fork_is_safe()


def capture_counts(capture_attackers: list[int], attackers: int) -> dict[str, float]:
    """The metrics row's capture columns: ``captured_total`` and, for K > 1, ``captured_by_<j>`` (SPEC §8.3)."""
    counts = {"captured_total": float(len(capture_attackers))}
    if attackers > 1:
        counts.update({f"captured_by_{j}": float(capture_attackers.count(j)) for j in range(attackers)})
    return counts


def _write_record(writer: RunWriter, record: StepRecord, captures: dict[str, float]) -> None:
    attacker = None
    if record.attacker_position is not None:
        attacker = (record.attacker_position, record.attacker_velocity)
    writer.write_step(record.t, record.ids, record.positions, record.velocities, record.zone, record.w_food,
                      record.w_attacker, attacker, dict(record.metrics, **captures))
