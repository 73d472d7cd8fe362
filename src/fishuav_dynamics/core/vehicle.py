"""Vehicle state, the one stepping function, and ``simulate`` (SPEC §1–§2).

:class:`VehicleBatch` holds N vehicles' plant and controller states. :meth:`VehicleBatch.hold`
flies every vehicle's world-frame velocity command for one hold interval; the UAV node (N = 1) and
the reference engine (the whole fleet) both call it, so there is one implementation.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from fishuav_dynamics.core import fleet_frames, frames, kernels
from fishuav_dynamics.core.params import QuadrotorParams

# Fleets at least this big use the numba thread pool (a node's single vehicle never does). Measured inside
# the reference engine (bench/reference.py --quick, evade N=27, 2 cores, quiet machine): serial 66x real
# time, pool 98x (vehicle hold 1.75 -> 0.82 ms per step). On a loaded machine an earlier kernel measured
# the pool slower (24x vs 50x): the pool only pays with a free core. With the register kernel (kernels.hold_fleet,
# issue 16; machine ~4x slower than usual, load 1-2) the hold took 2.5-2.8 ms serial and 1.6-2.1 ms on the pool.
PARALLEL_MIN_VEHICLES = 16
# numba's OpenMP layer (the one this install picks) would otherwise keep its threads spinning between steps,
# a second core burnt for nothing while the engine runs Python (CPU 2.0x wall -> 1.4x, wall unchanged); a
# user's own setting wins. libgomp reads it when the first parallel kernel loads it, i.e. after this import.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")
VectorOrFunction = Callable[[float], Sequence[float]] | Sequence[float] | np.ndarray


class WorldRows(NamedTuple):
    """A fleet's state rows as one array (``world_rows``): ``kind`` "dynamic" (``rows`` = plant rows (B, 13) of
    ``mode``) or "kinematic" (positions and velocities (B, 6)). Small and picklable: what a process that
    encodes odometry is sent instead of the four (B, 3) columns of ``world()``."""

    kind: str
    mode: str
    rows: np.ndarray


def world_from_rows(state: WorldRows) -> dict[str, np.ndarray]:
    """``world()`` (with body rates) of the vehicles ``state`` was taken from, bit for bit.

    Dynamic rows go through NumPy's ``frames.world_state`` (the oracle ``world()``'s compiled path equals), not
    the compiled one: a forked bag process that never called numba would pay ~0.3 s of CPU setting up its
    dispatch (measured: the child's CPU 0.38 -> 0.67 s in evade N = 27), more than NumPy's ~50 µs a step."""
    rows = np.asarray(state.rows, dtype=float)
    if state.kind == "dynamic":
        return frames.world_state(rows, state.mode)
    if state.kind == "kinematic":
        zeros = np.zeros((rows.shape[0], 3))
        return {"position": np.ascontiguousarray(rows[:, 0:3]), "velocity": np.ascontiguousarray(rows[:, 3:6]),
                "euler": zeros, "body_rates": zeros.copy()}
    raise ValueError(f"unknown vehicle kind {state.kind!r}")


@dataclasses.dataclass
class VehicleBatch:
    """States of N vehicles (NED/FRD inside; read them through :meth:`world`)."""

    params: QuadrotorParams
    plant: np.ndarray  # (N, 13), layout per mode in kernels
    control: np.ndarray  # (N, 11)
    rotor_speeds: np.ndarray  # (N, 4) applied, rad/s
    saturated_steps: np.ndarray  # (N,) count of integrator steps with clipped rotors
    steps: int = 0  # integrator steps flown so far

    @classmethod
    def hover(cls, params: QuadrotorParams, positions_enu: np.ndarray,
              yaw_enu: float | np.ndarray = math.pi / 2) -> VehicleBatch:
        """N vehicles at rest in hover at ``positions_enu`` (N, 3); default yaw faces north (psi_NED = 0)."""
        positions_enu = np.atleast_2d(np.asarray(positions_enu, dtype=float))
        n = positions_enu.shape[0]
        plant = np.zeros((n, kernels.PLANT_SIZE))
        plant[:, 0:3] = frames.enu_to_ned(positions_enu)
        euler_ned = frames.attitude_enu_to_ned(
            np.stack([np.zeros(n), np.zeros(n), np.broadcast_to(yaw_enu, (n,))], axis=-1))
        if params.mode == frames.RIGID_BODY_MODE:
            plant[:, 6:10] = frames.quaternion_wxyz_from_euler(euler_ned)
        else:
            plant[:, 6:9] = euler_ned
        control = np.zeros((n, kernels.CONTROL_SIZE))
        control[:, 6] = euler_ned[:, 2]  # held psi_d = current heading
        rotors = np.full((n, 4), params.hover_rotor_speed)
        return cls(params, plant, control, rotors, np.zeros(n, dtype=np.int64))

    def __len__(self) -> int:
        return self.plant.shape[0]

    def steps_for(self, duration: float) -> int:
        """Integrator steps in ``duration`` (must be a whole number of h)."""
        n = duration / self.params.integrator_step
        if abs(n - round(n)) > 1e-9 or n < 0:
            raise ValueError(f"duration {duration} s is not a whole number of h = {self.params.integrator_step}")
        return int(round(n))

    def hold(self, v_cmd_world: np.ndarray, duration: float, wind_world: np.ndarray | None = None) -> None:
        """Fly each vehicle's ENU velocity command (N, 3) for ``duration`` s (e.g. Δt = 0.2 s).

        ``wind_world``: the ENU wind (N, n_steps, 3) each vehicle meets at each integrator step (SPEC §8.4,
        e.g. from :class:`~fishuav_dynamics.core.wind.WindModel`); None = still air.
        """
        v_ned = np.ascontiguousarray(frames.enu_to_ned(np.atleast_2d(v_cmd_world)))
        n_steps = self.steps_for(duration)
        if wind_world is None:
            wind_ned = np.zeros((len(self), 0, 3))
        else:
            wind_ned = np.ascontiguousarray(frames.enu_to_ned(np.asarray(wind_world, dtype=float)))
            if wind_ned.shape != (len(self), n_steps, 3):
                raise ValueError(f"wind must be ({len(self)}, {n_steps}, 3), got {wind_ned.shape}")
        # vehicles are independent: spread a fleet over the cores (bit-identical to the serial loop)
        kernel = kernels.hold_fleet_parallel if len(self) >= PARALLEL_MIN_VEHICLES else kernels.hold_fleet
        kernel(self.plant, self.control, self.rotor_speeds, v_ned, wind_ned, n_steps,
               self.params.mode_index, self.params.as_array(), self.saturated_steps)
        self.steps += n_steps

    def world(self, body_rates: bool = True) -> dict[str, np.ndarray]:
        """ENU position/velocity, FLU Euler (roll, pitch, yaw) and (``body_rates``) FLU body rates, each (N, 3).

        The fleet's state comes from ``fleet_frames.world_pose`` / ``fleet_frames.world_state`` (bit for bit
        ``frames.world_state``, their oracle), in a few whole-array calls."""
        if not body_rates:
            return fleet_frames.world_pose(self.plant, self.params.mode)
        return fleet_frames.world_state(self.plant, self.params.mode)

    def world_rows(self, rows: np.ndarray) -> WorldRows:
        """What :meth:`world` of the vehicles ``rows`` is made from, as one small array (their plant rows,
        copied): :func:`world_from_rows` of it is ``take(rows).world()`` (a bag process computes it there)."""
        return WorldRows("dynamic", self.params.mode, self.plant[rows])

    def copy(self) -> VehicleBatch:
        return dataclasses.replace(self, plant=self.plant.copy(), control=self.control.copy(),
                                   rotor_speeds=self.rotor_speeds.copy(),
                                   saturated_steps=self.saturated_steps.copy())

    def take(self, rows: np.ndarray) -> VehicleBatch:
        """The vehicles ``rows`` as a new batch (copies)."""
        return VehicleBatch(self.params, self.plant[rows], self.control[rows], self.rotor_speeds[rows],
                            self.saturated_steps[rows], self.steps)

    def put(self, rows: np.ndarray, sub: VehicleBatch) -> None:
        """Write a batch made by :meth:`take` back into ``rows``."""
        self.plant[rows], self.control[rows] = sub.plant, sub.control
        self.rotor_speeds[rows], self.saturated_steps[rows] = sub.rotor_speeds, sub.saturated_steps


@dataclasses.dataclass
class KinematicBatch:
    """N point vehicles of thesis (4.8), x_{k,i+1} = x_{k,i} + Δt v_{k,i+1}: the same interface as
    :class:`VehicleBatch` (no attitude, no rotors), so a node or the engine swaps one for the other."""

    params: QuadrotorParams
    positions: np.ndarray  # (N, 3) m, ENU
    velocities: np.ndarray  # (N, 3) m/s, ENU: the command being flown
    steps: int = 0

    @classmethod
    def hover(cls, params: QuadrotorParams, positions_enu: np.ndarray, yaw_enu: float = 0.0) -> KinematicBatch:
        positions = np.atleast_2d(np.asarray(positions_enu, dtype=float)).copy()
        return cls(params, positions, np.zeros_like(positions))

    def __len__(self) -> int:
        return self.positions.shape[0]

    def steps_for(self, duration: float) -> int:
        return VehicleBatch.steps_for(self, duration)  # same whole-number-of-h rule

    def hold(self, v_cmd_world: np.ndarray, duration: float, wind_world: np.ndarray | None = None) -> None:
        """(4.8): move every vehicle by ``duration`` times its ENU command (N, 3); a point model has no
        drag, so ``wind_world`` must be None (configuration refuses wind with kinematic vehicles)."""
        if wind_world is not None:
            raise ValueError("kinematic vehicles fly no wind (SPEC §8.4 acts through drag on the dynamic model)")
        v = np.atleast_2d(np.asarray(v_cmd_world, dtype=float))
        self.positions = self.positions + duration * v
        self.velocities = v.copy()
        self.steps += self.steps_for(duration)

    def world(self, body_rates: bool = True) -> dict[str, np.ndarray]:
        zeros = np.zeros_like(self.positions)
        state = {"position": self.positions.copy(), "velocity": self.velocities.copy(), "euler": zeros}
        if body_rates:
            state["body_rates"] = zeros.copy()
        return state

    def world_rows(self, rows: np.ndarray) -> WorldRows:
        """:meth:`VehicleBatch.world_rows`: the positions and velocities of ``rows`` side by side, (B, 6)."""
        return WorldRows("kinematic", "", np.concatenate([self.positions[rows], self.velocities[rows]], axis=1))

    def take(self, rows: np.ndarray) -> KinematicBatch:
        return KinematicBatch(self.params, self.positions[rows], self.velocities[rows], self.steps)

    def put(self, rows: np.ndarray, sub: KinematicBatch) -> None:
        self.positions[rows], self.velocities[rows] = sub.positions, sub.velocities


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Samples of one simulated flight, world ENU / body FLU, SI units."""

    t: np.ndarray  # (S,) s
    position: np.ndarray  # (S, 3) m, ENU
    velocity: np.ndarray  # (S, 3) m/s, ENU
    euler: np.ndarray  # (S, 3) rad, roll pitch yaw of FLU in ENU
    body_rates: np.ndarray  # (S, 3) rad/s, FLU
    rotor_speeds: np.ndarray  # (S, 4) rad/s, applied
    saturated: np.ndarray  # (S,) bool, rotors clipped in the interval ending at this sample


def _as_function(value: VectorOrFunction, size: int, name: str) -> Callable[[float], np.ndarray]:
    if callable(value):
        return lambda t: np.asarray(value(t), dtype=float).reshape(size)
    const = np.asarray(value, dtype=float).reshape(size)
    if not np.all(np.isfinite(const)):
        raise ValueError(f"{name} must be finite")
    return lambda t: const


def simulate(params: QuadrotorParams, *, v_cmd: VectorOrFunction | None = None,
             rotor_speeds: VectorOrFunction | None = None, duration: float, mode: str | None = None,
             state0: VehicleBatch | None = None, sample_dt: float = 0.01,
             wind: VectorOrFunction | None = None) -> Trajectory:
    """Fly one vehicle closed loop (``v_cmd``: t -> ENU velocity) or open loop (``rotor_speeds``).

    RK4 at h with the controller every h (SPEC §1). Commands are evaluated at the start of every step.
    ``mode`` overrides ``params.mode`` (None keeps it). ``wind`` (ENU m/s, constant or t -> vector, held
    over each step; acts through ``params.linear_drag``) defaults to still air. ``state0`` defaults to hover
    at the origin facing north; it is not modified.
    """
    if (v_cmd is None) == (rotor_speeds is None):
        raise ValueError("give exactly one of v_cmd or rotor_speeds")
    if mode is not None:
        params = dataclasses.replace(params, mode=mode)
    vehicle = (state0.copy() if state0 is not None else VehicleBatch.hover(params, np.zeros((1, 3))))
    vehicle = dataclasses.replace(vehicle, params=params)
    if len(vehicle) != 1:
        raise ValueError("simulate flies one vehicle; state0 must hold exactly one")
    h = params.integrator_step
    per_sample = vehicle.steps_for(sample_dt)
    n_samples = int(round(duration / sample_dt))
    p, mode_index = params.as_array(), params.mode_index
    closed_loop = v_cmd is not None
    command = _as_function(v_cmd if closed_loop else rotor_speeds, 3 if closed_loop else 4,
                           "v_cmd" if closed_loop else "rotor_speeds")
    wind_at = _as_function(wind, 3, "wind") if wind is not None else None
    records = {"plant": [vehicle.plant[0].copy()], "rotors": [vehicle.rotor_speeds[0].copy()], "sat": [False]}
    x, c, w = vehicle.plant[0], vehicle.control[0], vehicle.rotor_speeds[0]
    for sample in range(n_samples):
        t0 = sample * sample_dt
        inputs = np.array([command(t0 + j * h) for j in range(per_sample)])
        air = (np.zeros((0, 3)) if wind_at is None else
               np.ascontiguousarray(frames.enu_to_ned(np.array([wind_at(t0 + j * h) for j in range(per_sample)]))))
        if closed_loop:
            hits = kernels.advance(x, c, w, np.ascontiguousarray(frames.enu_to_ned(inputs)), air, mode_index, p)
        else:
            hits = kernels.advance_open_loop(x, w, np.ascontiguousarray(inputs), air, mode_index, p)
        records["plant"].append(x.copy())
        records["rotors"].append(w.copy())
        records["sat"].append(hits > 0)
    world = frames.world_state(np.array(records["plant"]), params.mode)
    return Trajectory(t=np.arange(n_samples + 1) * sample_dt, position=world["position"],
                      velocity=world["velocity"], euler=world["euler"], body_rates=world["body_rates"],
                      rotor_speeds=np.array(records["rotors"]), saturated=np.array(records["sat"]))
