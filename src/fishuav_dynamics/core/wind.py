"""Wind of SPEC §8.4: a mean plus first-order Gauss–Markov gusts, one field for the fleet, optional
per-vehicle turbulence, each from a random stream of its own.

Model (each ENU axis independently, per integrator step h):

    w_g <- a w_g + sigma sqrt(1 - a^2) n,   a = exp(-h / T),   n ~ N(0, 1)

started from its stationary law (w_g(0) = sigma n_0), so the gust is a stationary process with standard
deviation sigma and correlation time T from t = 0. This is the first-order (longitudinal, u-component)
form of the Dryden model of MIL-F-8785C, H_u(s) = sigma sqrt(2 L / (pi V)) / (1 + (L/V) s), with
T = L/V, applied to every axis; the second-order v/w Dryden filters are not implemented.

The fleet field is the same for every vehicle at a given time (``w(t, x)`` is uniform in space). A
vehicle's wind is mean + fleet gust + its own turbulence (same law, its own sigma and T).

Streams (the scheme of ``fishuav_swarm.core.rng``: PCG64 from ``SeedSequence([seed, agent_id, WIND])``):
the fleet field uses ``agent_id = FLEET_WIND_ID``, vehicle k's turbulence ``agent_id = k``. Every hold
interval i (Δt, n = Δt/h steps) draws one ``standard_normal((n, 3))`` per stream in interval order (the
stationary start draws one ``standard_normal(3)`` first). A process that skips intervals (a UAV node that
rejoins) fast-forwards by drawing them, so the wind of interval i is a function of (seed, id, i) alone:
the UAV nodes and the reference engine fly the same air.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numba
import numpy as np

from fishuav_dynamics.core.paramspec import ConfigBlock, param

WIND = 3  # stream id (next to fishuav_swarm.core.rng's SENSOR = 0, LATTICE = 1, RADIO = 2)
FLEET_WIND_ID = 2_000_000  # agent_id of the fleet-wide field's stream


@dataclasses.dataclass(frozen=True)
class WindParams(ConfigBlock):
    """``world.wind``: SPEC §8.4 (all zero = still air, the thesis)."""

    BLOCK: ClassVar[str] = "world.wind"

    mean: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m/s", doc="mean wind, world ENU", length=3,
                                             low=-50.0, high=50.0)
    gust_std: float = param(0.0, unit="m/s", doc="sigma of the fleet-wide gusts, each axis", low=0.0, high=20.0)
    gust_time_constant: float = param(2.0, unit="s", doc="T, correlation time of the gusts", low=0.0,
                                      high=600.0, low_open=True)
    turbulence_std: float = param(0.0, unit="m/s", doc="sigma of each vehicle's own turbulence (0 = none)",
                                  low=0.0, high=20.0)
    turbulence_time_constant: float = param(0.5, unit="s", doc="correlation time of the per-vehicle turbulence",
                                            low=0.0, high=600.0, low_open=True)

    @property
    def enabled(self) -> bool:
        """Whether there is any wind at all (otherwise nothing is drawn and the vehicles fly still air)."""
        return any(v != 0.0 for v in self.mean) or self.gust_std > 0.0 or self.turbulence_std > 0.0


def wind_generator(seed: int, agent_id: int) -> np.random.Generator:
    """The WIND stream of ``agent_id`` (a vehicle id, or FLEET_WIND_ID): same scheme as every other stream."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, agent_id, WIND])))


def gauss_markov_sequence(state: np.ndarray, noise: np.ndarray, h: float, time_constant: float,
                          sigma: float) -> np.ndarray:
    """SPEC §8.4 gusts: w_g <- e^{-h/T} w_g + sigma sqrt(1 - e^{-2h/T}) n for each row of ``noise`` (n, 3).

    Returns the (n, 3) values, one per integrator step; ``state`` (3,) is updated in place to the last.
    """
    decay = math.exp(-h / time_constant)
    return _gauss_markov(state, np.ascontiguousarray(noise, dtype=np.float64), decay,
                         sigma * math.sqrt(1.0 - decay * decay))


@numba.njit(cache=True, nogil=True)
def _gauss_markov(state, noise, decay, scale):
    """The recursion of :func:`gauss_markov_sequence`, compiled (200 x 3 steps per hold interval and stream)."""
    out = np.empty_like(noise)
    for j in range(noise.shape[0]):
        for axis in range(3):
            state[axis] = decay * state[axis] + scale * noise[j, axis]
            out[j, axis] = state[axis]
    return out


class GustProcess:
    """One Gauss–Markov stream (the fleet field or a vehicle's turbulence), interval by interval."""

    def __init__(self, generator: np.random.Generator, sigma: float, time_constant: float, h: float,
                 n_steps: int) -> None:
        self.generator, self.sigma, self.time_constant, self.h, self.n_steps = (generator, sigma, time_constant,
                                                                                 h, n_steps)
        self.state = sigma * generator.standard_normal(3)  # stationary start
        self.next_interval = 0
        self._last: tuple[int, np.ndarray] | None = None

    def interval(self, index: int) -> np.ndarray:
        """(n_steps, 3) gust values of hold interval ``index`` (fast-forwards over skipped ones)."""
        if self._last is not None and self._last[0] == index:
            return self._last[1]
        if index < self.next_interval:
            raise ValueError(f"wind interval {index} is already past (next is {self.next_interval})")
        while True:
            noise = self.generator.standard_normal((self.n_steps, 3))
            values = gauss_markov_sequence(self.state, noise, self.h, self.time_constant, self.sigma)
            self.next_interval += 1
            if self.next_interval > index:
                self._last = (index, values)
                return values


class WindModel:
    """The air every vehicle of a run flies through, hold interval by hold interval (ENU, m/s)."""

    def __init__(self, params: WindParams, seed: int, integrator_step: float, hold_interval: float) -> None:
        self.params = params
        self.seed = seed
        self.h = integrator_step
        self.n_steps = int(round(hold_interval / integrator_step))
        self.mean = np.asarray(params.mean, dtype=float)
        self._fleet = (GustProcess(wind_generator(seed, FLEET_WIND_ID), params.gust_std, params.gust_time_constant,
                                   self.h, self.n_steps) if params.gust_std > 0.0 else None)
        self._turbulence: dict[int, GustProcess] = {}

    @property
    def enabled(self) -> bool:
        return self.params.enabled

    def fleet_interval(self, index: int) -> np.ndarray:
        """(n_steps, 3) fleet-wide wind (mean + gusts) over hold interval ``index``."""
        field = np.broadcast_to(self.mean, (self.n_steps, 3)).copy()
        if self._fleet is not None:
            field += self._fleet.interval(index)
        return field

    def interval(self, index: int, vehicle_ids: np.ndarray) -> np.ndarray:
        """(len(ids), n_steps, 3) wind each vehicle meets over hold interval ``index``."""
        ids = [int(k) for k in np.atleast_1d(vehicle_ids)]
        out = np.broadcast_to(self.fleet_interval(index), (len(ids), self.n_steps, 3)).copy()
        if self.params.turbulence_std > 0.0:
            for row, k in enumerate(ids):
                process = self._turbulence.get(k)
                if process is None:
                    process = GustProcess(wind_generator(self.seed, k), self.params.turbulence_std,
                                          self.params.turbulence_time_constant, self.h, self.n_steps)
                    self._turbulence[k] = process
                out[row] += process.interval(index)
        return out
