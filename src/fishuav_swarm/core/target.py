"""A moving target and the diffusion constant-velocity (α–β) estimator, SPEC §8.1 (X, off by default).

Truth. :class:`TargetMotion` gives w⁰(t_i) and its velocity u⁰(t_i) at network step i (t_i = i Δt), for the
kinds of ``mission.target_motion`` (:class:`TargetMotionParams`). Every deterministic kind is a closed form in
t_i, so ``position(i)`` is the same float in every process that computes it; ``random_walk`` is sequential
from a stream of its own (below) and fast-forwards over skipped steps, so its step i is a function of
(seed, i) alone as well.

Estimator (``swarm.target_estimator = constant_velocity``), per agent k, besides w^f a velocity u^f (u^f_0 = 0):

* predict  w̄ = w^f_{k,i−1} + Δt u^f_{k,i−1}                         (:func:`cv_predict`)
* adapt    e = s^f_{k,i} − w̄,  ψ^f = w̄ + μe,  ψ^u = u^f_{k,i−1} + (κ/Δt)e   (:func:`cv_adapt`)
* combine  w^f_{k,i} = Σ_l a_lk ψ^f_l,  u^f_{k,i} = Σ_l a_lk ψ^u_l   (:func:`cv_combine` = ``atc.combine_step``)

κ = 0 with u^f ≡ 0 is the thesis's ``position`` estimator bit for bit (ψ^f is computed as (1 − μ)w̄ + μs by
``atc.adapt_step``). Pursuit (Zone I): v^a = (w^f − x)/max(‖w^f − x‖, r_arr) + u^f/α (:func:`pursuit_velocity`).

Random stream (the scheme of :mod:`fishuav_swarm.core.rng`): ``PCG64(SeedSequence([seed, TARGET_ID, TARGET]))``.
At construction one ``standard_normal(3)`` (the stationary start of the OU velocity), then one
``standard_normal(3)`` per network step i -> i + 1. Only ``random_walk`` draws; every other kind draws nothing.

Batch convention as in :mod:`.atc`: own quantities (B, 3), neighbour intermediates (B, K, 3) + mask (B, K),
weights (B, 1 + K) from :mod:`.weights`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from fishuav_dynamics.core.paramspec import ConfigBlock, ConfigError, param, validate_value
from fishuav_swarm.core import atc, zones

TARGET = 4  # stream id (next to rng.SENSOR = 0, LATTICE = 1, RADIO = 2 and wind.WIND = 3)
TARGET_ID = 3_000_000  # agent_id of the target's stream (rng.ATTACKER_ID = 1e6, wind.FLEET_WIND_ID = 2e6)

MOTION_KINDS = ("static", "linear", "circle", "figure8", "waypoints", "random_walk")
TARGET_ESTIMATORS = ("position", "constant_velocity")


@dataclasses.dataclass(frozen=True)
class TargetMotionParams(ConfigBlock):
    """``mission.target_motion``: how the food w⁰ moves, SPEC §8.1 (``static`` = the thesis).

    The start w⁰(0) is ``mission.target`` for every kind except ``circle``, whose centre it is (the target
    starts at centre + (radius, 0, 0)).
    """

    BLOCK: ClassVar[str] = "mission.target_motion"

    kind: str = param("static", doc="static | linear | circle | figure8 | waypoints | random_walk",
                      choices=MOTION_KINDS)
    velocity: tuple[float, float, float] = param((1.0, 0.0, 0.0), unit="m/s", length=3, low=-50.0, high=50.0,
                                                 doc="linear: constant velocity u⁰, world ENU")
    radius: float = param(20.0, unit="m", low=0.0, high=10_000.0,
                          doc="circle: radius ρ around mission.target, horizontal plane")
    speed: float = param(1.0, unit="m/s", low=0.0, high=50.0,
                         doc="circle: horizontal speed (ω = speed/radius, counter-clockwise from above); "
                             "waypoints: speed along the path")
    vertical_amplitude: float = param(0.0, unit="m", low=0.0, high=10_000.0,
                                      doc="circle: A of z = c_z + A sin(ω t) (0 = flat circle)")
    amplitude: float = param(20.0, unit="m", low=0.0, high=10_000.0,
                             doc="figure8: a of c + a(sin ωt, sin ωt cos ωt, 0)")
    angular_rate: float = param(0.04, unit="rad/s", low=0.0, high=100.0,
                                doc="figure8: ω (peak speed a ω sqrt 2 at the crossing)")
    waypoints: tuple[float, ...] = param((70.0, 50.0, 50.0, 70.0, 70.0, 50.0, 50.0, 70.0, 50.0), unit="m",
                                         low=-1e6, high=1e6,
                                         doc="waypoints: flat x1, y1, z1, x2, ... (a multiple of 3, >= 3), "
                                             "visited in turn from mission.target")
    loop: bool = param(True, doc="waypoints: after the last one, fly back to the start and repeat (else stop)")
    sigma: float = param(0.5, unit="m/s", low=0.0, high=50.0,
                         doc="random_walk: stationary std of each velocity axis (Ornstein–Uhlenbeck)")
    time_constant: float = param(10.0, unit="s", low=0.0, high=1e6, low_open=True,
                                 doc="random_walk: correlation time T of the velocity")
    speed_max: float = param(1.5, unit="m/s", low=0.0, high=50.0, doc="random_walk: cap on ‖u⁰‖")

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):  # ranges also when built directly, not only from YAML
            validate_value(f"{self.BLOCK}.{field.name}", field, getattr(self, field.name))
        prefix = self.BLOCK
        if len(self.waypoints) % 3:
            raise ConfigError(f"{prefix}.waypoints", f"needs x, y, z triples: {len(self.waypoints)} values "
                              "is not a multiple of 3")
        if self.kind == "circle":
            for name in ("radius", "speed"):
                if getattr(self, name) <= 0.0:
                    raise ConfigError(f"{prefix}.{name}", "must be > 0 for kind circle")
        elif self.kind == "figure8":
            for name in ("amplitude", "angular_rate"):
                if getattr(self, name) <= 0.0:
                    raise ConfigError(f"{prefix}.{name}", "must be > 0 for kind figure8")
        elif self.kind == "waypoints":
            if len(self.waypoints) < 3:
                raise ConfigError(f"{prefix}.waypoints", "kind waypoints needs at least one x, y, z triple")
            if self.speed <= 0.0:
                raise ConfigError(f"{prefix}.speed", "must be > 0 for kind waypoints")
        elif self.kind == "random_walk" and self.speed_max <= 0.0:
            raise ConfigError(f"{prefix}.speed_max", "must be > 0 for kind random_walk")

    @property
    def moving(self) -> bool:
        """Whether the target moves at all (``static`` is the thesis)."""
        return self.kind != "static"


# --- truth: closed forms, SPEC §8.1 -------------------------------------------------------------------------

def linear_state(start: np.ndarray, velocity: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear target w⁰(t) = w⁰(0) + u⁰ t, u⁰ constant, SPEC §8.1; ``(position (3,), velocity (3,))``."""
    velocity = np.array(velocity, dtype=float)
    return np.asarray(start, dtype=float) + velocity * t, velocity


def circle_state(centre: np.ndarray, radius: float, speed: float, vertical_amplitude: float,
                 t: float) -> tuple[np.ndarray, np.ndarray]:
    """Circle w⁰(t) = c + (ρ cos ωt, ρ sin ωt, A sin ωt), ω = speed/ρ, SPEC §8.1; ``(position, velocity)``.

    Counter-clockwise seen from above (ENU), starting at c + (ρ, 0, 0); ``speed`` is the horizontal speed.
    """
    omega = speed / radius
    phase = omega * t
    c, s = np.cos(phase), np.sin(phase)
    position = np.asarray(centre, dtype=float) + np.array([radius * c, radius * s, vertical_amplitude * s])
    velocity = omega * np.array([-radius * s, radius * c, vertical_amplitude * c])
    return position, velocity


def figure8_state(centre: np.ndarray, amplitude: float, angular_rate: float,
                  t: float) -> tuple[np.ndarray, np.ndarray]:
    """Figure-8 (Lissajous 1:2) w⁰(t) = c + a(sin ωt, sin ωt cos ωt, 0), SPEC §8.1; ``(position, velocity)``.

    u⁰ = aω(cos ωt, cos 2ωt, 0): it starts at c heading (1, 1, 0)/√2 at the peak speed aω√2.
    """
    phase = angular_rate * t
    s, c = np.sin(phase), np.cos(phase)
    position = np.asarray(centre, dtype=float) + amplitude * np.array([s, s * c, 0.0])
    velocity = amplitude * angular_rate * np.array([c, np.cos(2.0 * phase), 0.0])
    return position, velocity


def waypoint_path(start: np.ndarray, waypoints: np.ndarray | tuple[float, ...], loop: bool) -> np.ndarray:
    """The polyline w⁰(0) = start, waypoint 1, ..., waypoint n (, start again if ``loop``); (n + 1 [+ 1], 3)."""
    points = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    start = np.asarray(start, dtype=float).reshape(1, 3)
    return np.concatenate([start, points, start] if loop else [start, points])


def waypoints_state(path: np.ndarray, speed: float, loop: bool, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints w⁰(t): along ``path`` (:func:`waypoint_path`) at constant speed, SPEC §8.1.

    Arc length σ = speed t (mod the loop length if ``loop``); at the end of an open path the target stops
    (u⁰ = 0). Waypoint j is reached at t = (length of the path up to it)/speed, exactly there.
    """
    path = np.asarray(path, dtype=float)
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    total = cumulative[-1]
    arc = speed * t
    if loop:
        arc = math.fmod(arc, total)
    elif arc >= total:
        return path[-1].copy(), np.zeros(3)
    segment = int(np.searchsorted(cumulative, arc, side="right")) - 1  # never a zero-length (repeated) one
    direction = (path[segment + 1] - path[segment]) / lengths[segment]
    return path[segment] + (arc - cumulative[segment]) * direction, speed * direction


def ou_velocity_step(state: np.ndarray, noise: np.ndarray, dt: float, time_constant: float,
                     sigma: float) -> np.ndarray:
    """Exact Ornstein–Uhlenbeck step u <- e^{−Δt/T} u + σ sqrt(1 − e^{−2Δt/T}) n per axis, SPEC §8.1; (3,).

    Stationary: each axis keeps std σ and lag-τ correlation e^{−τ/T} for any Δt.
    """
    decay = math.exp(-dt / time_constant)
    return decay * np.asarray(state, dtype=float) + sigma * math.sqrt(1.0 - decay * decay) * np.asarray(noise)


def capped_velocity(velocity: np.ndarray, speed_max: float) -> np.ndarray:
    """The random walk's velocity u⁰ = u min(1, speed_max/‖u‖), SPEC §8.1 (the speed cap); (3,)."""
    velocity = np.asarray(velocity, dtype=float)
    speed = float(np.linalg.norm(velocity))
    return velocity * (speed_max / speed) if speed > speed_max else velocity.copy()


def target_generator(seed: int) -> np.random.Generator:
    """The target's stream: PCG64 from ``SeedSequence([seed, TARGET_ID, TARGET])`` (scheme of :mod:`.rng`)."""
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, TARGET_ID, TARGET])))


class TargetMotion:
    """The truth w⁰(t_i) and u⁰(t_i), t_i = i Δt, advanced once per network step Δt (SPEC §8.1).

    ``start`` is ``mission.target`` (the circle's centre). Deterministic kinds are closed forms in t_i (any
    order works); ``random_walk`` wants nondecreasing i (it raises on an index already past) and fast-forwards
    over skipped steps, drawing them, so step i does not depend on which steps were asked for. The random
    walk's position is held piecewise linear: w⁰(t_{i+1}) = w⁰(t_i) + Δt u⁰(t_i).
    """

    def __init__(self, params: TargetMotionParams, start: np.ndarray, seed: int, dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.params, self.seed, self.dt = params, int(seed), float(dt)
        self.start = np.array(start, dtype=float).reshape(3)
        self._path = None
        if params.kind == "waypoints":
            self._path = waypoint_path(self.start, params.waypoints, params.loop)
            if not np.linalg.norm(np.diff(self._path, axis=0), axis=-1).sum() > 0.0:
                raise ConfigError(f"{params.BLOCK}.waypoints", "every waypoint equals the start "
                                  f"{self.start.tolist()} (mission.target): the path has no length")
        self._generator = None
        if params.kind == "random_walk":
            self._generator = target_generator(self.seed)
            self._index = 0
            self._position = self.start.copy()
            self._ou_state = params.sigma * self._generator.standard_normal(3)  # stationary start
            self._velocity = capped_velocity(self._ou_state, params.speed_max)

    def state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(w⁰(t_i) (3,), u⁰(t_i) (3,))`` for step index i >= 0 (fresh arrays)."""
        i = int(i)
        if i < 0:
            raise ValueError(f"step index must be >= 0, got {i}")
        p, t = self.params, i * self.dt
        if p.kind == "static":
            return self.start.copy(), np.zeros(3)
        if p.kind == "linear":
            return linear_state(self.start, p.velocity, t)
        if p.kind == "circle":
            return circle_state(self.start, p.radius, p.speed, p.vertical_amplitude, t)
        if p.kind == "figure8":
            return figure8_state(self.start, p.amplitude, p.angular_rate, t)
        if p.kind == "waypoints":
            return waypoints_state(self._path, p.speed, p.loop, t)
        return self._random_walk(i)

    def position(self, i: int) -> np.ndarray:
        """w⁰(t_i), m, world ENU; (3,)."""
        return self.state(i)[0]

    def velocity(self, i: int) -> np.ndarray:
        """u⁰(t_i), the target's true velocity, m/s, world ENU; (3,)."""
        return self.state(i)[1]

    def _random_walk(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if i < self._index:
            raise ValueError(f"random-walk target: step {i} is already past (now at {self._index})")
        p = self.params
        while self._index < i:
            self._position = self._position + self.dt * self._velocity
            self._ou_state = ou_velocity_step(self._ou_state, self._generator.standard_normal(3), self.dt,
                                              p.time_constant, p.sigma)
            self._velocity = capped_velocity(self._ou_state, p.speed_max)
            self._index += 1
        return self._position.copy(), self._velocity.copy()


# --- estimator: diffusion α–β (constant velocity), SPEC §8.1 ----------------------------------------------

def benedict_bordner_kappa(mu: float) -> float:
    """Benedict–Bordner velocity gain κ = μ²/(2 − μ) (1/6 at μ = 0.5), SPEC §8.1."""
    return mu * mu / (2.0 - mu)


def critical_kappa(mu: float) -> float:
    """Critically damped velocity gain κ_c = (1 − √(1 − μ))² (≈ 0.0858 at μ = 0.5), X.

    The α–β error dynamics have the characteristic polynomial z² − (2 − μ − κ)z + (1 − μ); κ_c makes its
    roots a double root √(1 − μ). Above κ_c the roots are complex with the same modulus √(1 − μ) (no faster,
    but oscillating and noisier); below it one root is slower.
    """
    return (1.0 - math.sqrt(1.0 - mu)) ** 2


def cv_stable(mu: float, kappa: float) -> bool:
    """Stability region of the α–β filter: 0 < μ, 0 < κ and 4 − 2μ − κ > 0, SPEC §8.1."""
    return bool(mu > 0.0 and kappa > 0.0 and 4.0 - 2.0 * mu - kappa > 0.0)


def cv_initial(first_measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Initial state w^f_0 = s_0, u^f_0 = 0, SPEC §8.1 / §3.2; ``(w (B, 3), u (B, 3))``."""
    w = atc.initial_estimate(first_measurement)
    return w, np.zeros_like(w)


def cv_predict(w_prev: np.ndarray, u_prev: np.ndarray, dt: float) -> np.ndarray:
    """Predict w̄ = w^f_{k,i−1} + Δt u^f_{k,i−1}, SPEC §8.1; (B, 3)."""
    return np.asarray(w_prev, dtype=float) + dt * np.asarray(u_prev, dtype=float)


def cv_adapt(w_bar: np.ndarray, u_prev: np.ndarray, s: np.ndarray, mu: float, kappa: float,
             dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Adapt e = s − w̄, ψ^f = w̄ + μe, ψ^u = u^f_{k,i−1} + (κ/Δt)e, SPEC §8.1; ``(ψ^f, ψ^u)`` (B, 3) each.

    ψ^f is evaluated as (1 − μ)w̄ + μs by :func:`atc.adapt_step` (the same value algebraically), so with
    u ≡ 0 (w̄ = w) it is the ``position`` estimator's ψ bit for bit.
    """
    w_bar = np.asarray(w_bar, dtype=float)
    innovation = np.asarray(s, dtype=float) - w_bar
    psi_f = atc.adapt_step(w_bar, s, mu)
    psi_u = np.asarray(u_prev, dtype=float) + (kappa / dt) * innovation
    return psi_f, psi_u


def cv_combine(own_psi_f: np.ndarray, own_psi_u: np.ndarray, neighbor_psi_f: np.ndarray,
               neighbor_psi_u: np.ndarray, weights: np.ndarray,
               neighbor_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Combine w^f_k = Σ_l a_lk ψ^f_l, u^f_k = Σ_l a_lk ψ^u_l (:func:`atc.combine_step` twice), SPEC §8.1."""
    return (atc.combine_step(own_psi_f, neighbor_psi_f, weights, neighbor_mask),
            atc.combine_step(own_psi_u, neighbor_psi_u, weights, neighbor_mask))


def cv_noncooperative_step(w_prev: np.ndarray, u_prev: np.ndarray, s: np.ndarray, mu: float, kappa: float,
                           dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Non-cooperative baseline: predict and adapt, no combine (w = ψ^f, u = ψ^u), SPEC §8.1; (B, 3) each."""
    return cv_adapt(cv_predict(w_prev, u_prev, dt), u_prev, s, mu, kappa, dt)


def cv_noise_gains(mu: float, kappa: float, dt: float) -> tuple[float, float]:
    """Steady-state variance ratios of one α–β filter on white noise of variance σ² (Kalata 1984), X.

    Returns ``(var(w − w⁰)/σ², var(u − u⁰)/σ²)`` = ((2μ² + 2κ − 3μκ)/(μ(4 − 2μ − κ)), 2κ²/(Δt² μ(4 − 2μ − κ)))
    for the non-cooperative filter; κ = 0 gives the ``position`` estimator's μ/(2 − μ). The diffusion combine
    lowers both further.
    """
    denominator = mu * (4.0 - 2.0 * mu - kappa)
    return ((2.0 * mu * mu + 2.0 * kappa - 3.0 * mu * kappa) / denominator,
            2.0 * kappa * kappa / (dt * dt * denominator))


def position_estimator_lag(mu: float, speed: float, dt: float) -> float:
    """Steady-state lag of the ``position`` estimator behind a target at constant speed: vΔt(1 − μ)/μ, m, X.

    (the mean of ψ = (1 − μ)w + μs settles where μ·lag = (1 − μ)(lag + vΔt)); the α–β filter's is 0.
    """
    return speed * dt * (1.0 - mu) / mu


# --- pursuit and metrics, SPEC §8.1 --------------------------------------------------------------------------

def pursuit_velocity(position: np.ndarray, w_food: np.ndarray, u_food: np.ndarray, arrival_radius: float,
                     alpha: float) -> np.ndarray:
    """Zone-I pursuit v^a = (w^f − x)/max(‖w^f − x‖, r_arr) + u^f/α, SPEC §8.1 (4.9 with feed-forward); (B, 3).

    After the α weighting of (4.24) the fed-forward term is exactly u^f. With α = 0, v^a carries no weight in
    (4.24) at all, so the feed-forward is left out (no division by zero) and this is (4.9).
    """
    v_a = zones.foraging_velocity(position, w_food, arrival_radius)
    if alpha == 0.0:
        return v_a
    return v_a + np.asarray(u_food, dtype=float) / alpha


def tracking_lag(w_food: np.ndarray, truth: np.ndarray, truth_velocity: np.ndarray) -> float:
    """Tracking lag mean_k (w⁰ − w^f_k)·û⁰, m: how far the estimates trail along the motion, SPEC §8.1.

    > 0 behind the target, < 0 ahead; 0 when the target is at rest (u⁰ = 0).
    """
    truth_velocity = np.asarray(truth_velocity, dtype=float)
    speed = float(np.linalg.norm(truth_velocity))
    if speed == 0.0:
        return 0.0
    behind = np.asarray(truth, dtype=float) - np.asarray(w_food, dtype=float)
    return float(np.mean(behind @ (truth_velocity / speed)))


def cross_track_error(w_food: np.ndarray, truth: np.ndarray, truth_velocity: np.ndarray) -> float:
    """RMS over agents of the part of w^f − w⁰ across the motion, m (the whole error when u⁰ = 0), X."""
    error = np.asarray(w_food, dtype=float) - np.asarray(truth, dtype=float)
    truth_velocity = np.asarray(truth_velocity, dtype=float)
    speed = float(np.linalg.norm(truth_velocity))
    if speed > 0.0:
        along = truth_velocity / speed
        error = error - (error @ along)[..., None] * along
    return float(np.sqrt(np.mean(np.sum(error * error, axis=-1))))


def velocity_msd(u_food: np.ndarray, truth_velocity: np.ndarray) -> float:
    """Velocity MSD mean_k ‖u^f_k − u⁰‖², (m/s)² — the noise the feed-forward u^f/α puts into the command, X."""
    error = np.asarray(u_food, dtype=float) - np.asarray(truth_velocity, dtype=float)
    return float(np.mean(np.sum(error * error, axis=-1)))
