"""A moving target (truth) and the diffusion constant-velocity estimator, SPEC §8.1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fishuav_dynamics.core import wind
from fishuav_dynamics.core.paramspec import ConfigError
from fishuav_swarm.core import atc, metrics, rng, zones
from fishuav_swarm.core import target as tg

CENTRE = np.array([50.0, 50.0, 50.0])
DT = 0.2
MU = 0.5


def motion(**kwargs) -> tg.TargetMotion:
    seed = kwargs.pop("seed", 7)
    dt = kwargs.pop("dt", DT)
    start = kwargs.pop("start", CENTRE)
    return tg.TargetMotion(tg.TargetMotionParams(**kwargs), start, seed, dt)


def central_difference(m: tg.TargetMotion, i: int, dt: float = DT) -> np.ndarray:
    """(w⁰(t_{i+1}) − w⁰(t_{i−1}))/(2Δt), for checking the closed-form velocities."""
    return (m.position(i + 1) - m.position(i - 1)) / (2.0 * dt)


# --- truth: each kind's closed form -----------------------------------------------------------------------

def test_static_is_the_start_for_every_step_and_draws_nothing(monkeypatch):
    monkeypatch.setattr(tg, "target_generator", lambda seed: pytest.fail("static drew from the target stream"))
    m = motion()
    for i in (0, 1, 17, 10_000, 3):
        assert np.array_equal(m.position(i), CENTRE) and np.array_equal(m.velocity(i), np.zeros(3))
    m.position(5)[0] = -1.0  # a returned array is the caller's
    assert np.array_equal(m.position(5), CENTRE)


def test_linear_is_start_plus_velocity_times_t():
    m = motion(kind="linear", velocity=(0.8, -0.6, 0.1))
    for i in (0, 1, 250, 1499):
        assert np.array_equal(m.position(i), CENTRE + np.array([0.8, -0.6, 0.1]) * (i * DT))
        assert np.array_equal(m.velocity(i), [0.8, -0.6, 0.1])


def test_closed_forms_are_the_same_float_whoever_computes_them_in_any_order():
    for kind in ("linear", "circle", "figure8", "waypoints"):
        a, b = motion(kind=kind), motion(kind=kind, seed=99)
        forward = [a.position(i) for i in range(0, 400, 7)]
        backward = [b.position(i) for i in reversed(range(0, 400, 7))][::-1]
        assert all(np.array_equal(x, y) for x, y in zip(forward, backward, strict=True)), kind


def test_circle_radius_speed_start_and_sense():
    radius, speed, amplitude = 20.0, 1.5, 3.0
    m = motion(kind="circle", radius=radius, speed=speed, vertical_amplitude=amplitude)
    omega = speed / radius
    assert np.array_equal(m.position(0), CENTRE + [radius, 0.0, 0.0])
    for i in range(1, 600, 13):
        offset, velocity = m.position(i) - CENTRE, m.velocity(i)
        assert math.hypot(offset[0], offset[1]) == pytest.approx(radius, rel=1e-12)
        assert math.hypot(velocity[0], velocity[1]) == pytest.approx(speed, rel=1e-12)
        assert offset[0] * velocity[1] - offset[1] * velocity[0] > 0.0  # counter-clockwise seen from above
        assert offset[2] == pytest.approx(amplitude * math.sin(omega * i * DT), abs=1e-12)
        np.testing.assert_allclose(velocity, central_difference(m, i), atol=speed * (omega * DT) ** 2)
    quarter = motion(kind="circle", radius=radius, speed=speed, dt=(math.pi / 2.0) / omega)
    np.testing.assert_allclose(quarter.position(1), CENTRE + [0.0, radius, 0.0], atol=1e-12)
    flat = motion(kind="circle", radius=radius, speed=speed)
    assert all(flat.position(i)[2] == CENTRE[2] for i in range(0, 600, 11))


def test_figure8_shape():
    amplitude, rate = 20.0, 0.05
    m = motion(kind="figure8", amplitude=amplitude, angular_rate=rate)
    period_steps = int(round(2.0 * math.pi / rate / DT))
    points = np.array([m.position(i) for i in range(period_steps + 1)]) - CENTRE
    assert np.array_equal(points[0], np.zeros(3)) and np.all(points[:, 2] == 0.0)
    phase = rate * DT * np.arange(period_steps + 1)
    np.testing.assert_allclose(points[:, 1], points[:, 0] * np.cos(phase), atol=1e-12)  # y = x cos ωt
    assert points[:, 0].max() == pytest.approx(amplitude, rel=1e-4)
    assert points[:, 1].max() == pytest.approx(amplitude / 2.0, rel=1e-3)
    assert points[:, 1].min() == pytest.approx(-amplitude / 2.0, rel=1e-3)
    left = points[:, 0] < 0.0  # two lobes: y changes sign with the lobe and within it (a figure 8)
    assert (points[left, 1] > 0.0).any() and (points[left, 1] < 0.0).any()
    np.testing.assert_allclose(m.velocity(0), amplitude * rate * np.array([1.0, 1.0, 0.0]))  # peak aω√2
    for i in range(1, period_steps, 17):
        np.testing.assert_allclose(m.velocity(i), central_difference(m, i), atol=amplitude * rate * (rate * DT) ** 2)


WAYPOINTS = (10.0, 0.0, 0.0, 10.0, 10.0, 0.0, 10.0, 10.0, 5.0)  # from the origin: legs of 10, 10, 5 (+ 15 back)


def test_waypoints_timing_open_path_stops_at_the_end():
    m = motion(kind="waypoints", waypoints=WAYPOINTS, speed=1.0, loop=False, dt=0.5, start=np.zeros(3))
    # at 1 m/s and dt = 0.5 s the waypoints are reached at steps 20, 40, 50, exactly
    assert np.array_equal(m.position(0), np.zeros(3))
    assert np.array_equal(m.position(20), [10.0, 0.0, 0.0])
    assert np.array_equal(m.position(40), [10.0, 10.0, 0.0])
    assert np.array_equal(m.position(50), [10.0, 10.0, 5.0])
    np.testing.assert_allclose(m.position(10), [5.0, 0.0, 0.0])
    np.testing.assert_allclose(m.position(30), [10.0, 5.0, 0.0])
    np.testing.assert_allclose(m.velocity(0), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(m.velocity(20), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(m.velocity(45), [0.0, 0.0, 1.0])
    for i in (50, 51, 10_000):
        assert np.array_equal(m.position(i), [10.0, 10.0, 5.0]) and np.array_equal(m.velocity(i), np.zeros(3))
    speeds = [np.linalg.norm(m.position(i + 1) - m.position(i)) / 0.5 for i in range(50)]
    np.testing.assert_allclose(speeds, 1.0, rtol=1e-12)


def test_waypoints_loop_returns_to_the_start_and_repeats():
    m = motion(kind="waypoints", waypoints=WAYPOINTS, speed=1.0, loop=True, dt=0.5, start=np.zeros(3))
    period = 80  # (10 + 10 + 5 + 15) m at 1 m/s, dt = 0.5 s
    np.testing.assert_allclose(m.velocity(50), -np.array([10.0, 10.0, 5.0]) / 15.0)
    np.testing.assert_allclose(m.position(65), [5.0, 5.0, 2.5])
    assert np.array_equal(m.position(period), np.zeros(3))
    for i in (3, 20, 44, 57):
        np.testing.assert_allclose(m.position(i + 2 * period), m.position(i), atol=1e-12)
        np.testing.assert_allclose(m.velocity(i + 2 * period), m.velocity(i), atol=1e-12)


def test_repeated_waypoints_are_passed_and_a_pathless_list_is_refused():
    m = motion(kind="waypoints", waypoints=(10.0, 0.0, 0.0, 10.0, 0.0, 0.0, 10.0, 10.0, 0.0), loop=False,
               dt=0.5, start=np.zeros(3))
    assert np.array_equal(m.position(20), [10.0, 0.0, 0.0])
    np.testing.assert_allclose(m.velocity(20), [0.0, 1.0, 0.0])
    with pytest.raises(ConfigError) as err:
        motion(kind="waypoints", waypoints=(1.0, 2.0, 3.0), start=np.array([1.0, 2.0, 3.0]))
    assert err.value.field == "mission.target_motion.waypoints"


# --- truth: random walk ---------------------------------------------------------------------------------

def test_random_walk_speed_cap():
    m = motion(kind="random_walk", sigma=3.0, time_constant=2.0, speed_max=1.0)
    speeds = np.array([np.linalg.norm(m.velocity(i)) for i in range(3000)])
    assert speeds.max() <= 1.0 + 1e-12 and speeds.max() > 1.0 - 1e-12 and (speeds < 1.0).any()


def test_random_walk_is_an_ou_velocity_with_the_stated_spread_and_correlation():
    sigma, time_constant, steps = 0.5, 2.0, 20_000
    m = motion(kind="random_walk", sigma=sigma, time_constant=time_constant, speed_max=50.0)
    states = [m.state(i) for i in range(steps)]
    velocity = np.array([v for _, v in states])
    position = np.array([p for p, _ in states])
    np.testing.assert_allclose(velocity.std(axis=0), sigma, rtol=0.1)
    np.testing.assert_allclose(velocity.mean(axis=0), 0.0, atol=0.1)
    lag1 = [np.corrcoef(velocity[:-1, k], velocity[1:, k])[0, 1] for k in range(3)]
    np.testing.assert_allclose(lag1, math.exp(-DT / time_constant), atol=0.01)
    np.testing.assert_allclose(np.diff(position, axis=0), DT * velocity[:-1], atol=1e-9)  # w⁰ integrates u⁰
    assert np.array_equal(position[0], CENTRE)


def test_random_walk_reproducible_and_from_its_own_stream():
    def walk(seed):
        m = motion(kind="random_walk", seed=seed)
        return np.array([m.position(i) for i in range(200)])

    np.random.seed(1)
    first = walk(5)
    np.random.seed(2)  # the legacy global state plays no part
    assert np.array_equal(first, walk(5))
    assert not np.allclose(first, walk(6))
    # the stream is SeedSequence([seed, TARGET_ID, TARGET]): its first draw is the stationary start
    m = tg.TargetMotion(tg.TargetMotionParams(kind="random_walk", speed_max=50.0), CENTRE, 5, DT)
    expected = tg.TargetMotionParams().sigma * np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([5, tg.TARGET_ID, tg.TARGET]))).standard_normal(3)
    assert np.array_equal(m.velocity(0), expected)
    assert tg.TARGET not in (rng.SENSOR, rng.LATTICE, rng.RADIO, wind.WIND)
    assert tg.TARGET_ID not in (rng.ATTACKER_ID, wind.FLEET_WIND_ID, rng.FLEET_ID)
    others = [rng.agent_generator(5, k, s).standard_normal(3) for k in (0, 1, 26, rng.ATTACKER_ID)
              for s in (rng.SENSOR, rng.LATTICE, rng.RADIO)] + [wind.wind_generator(5, wind.FLEET_WIND_ID)
                                                                 .standard_normal(3)]
    ours = tg.target_generator(5).standard_normal(3)
    assert not any(np.array_equal(ours, o) for o in others)


def test_random_walk_fast_forward_equals_stepping():
    stepped = motion(kind="random_walk", seed=3)
    path = [stepped.state(i) for i in range(301)]
    skipping = motion(kind="random_walk", seed=3)
    for i in (0, 0, 1, 37, 37, 120, 300):
        position, velocity = skipping.state(i)
        assert np.array_equal(position, path[i][0]) and np.array_equal(velocity, path[i][1])
    with pytest.raises(ValueError, match="already past"):
        skipping.position(299)


# --- configuration --------------------------------------------------------------------------------------

@pytest.mark.parametrize("values, field", [
    ({"kind": "circle", "radius": 0.0}, "radius"),
    ({"kind": "circle", "speed": 0.0}, "speed"),
    ({"kind": "figure8", "amplitude": 0.0}, "amplitude"),
    ({"kind": "figure8", "angular_rate": 0.0}, "angular_rate"),
    ({"kind": "waypoints", "waypoints": [1.0, 2.0, 3.0, 4.0]}, "waypoints"),
    ({"kind": "waypoints", "waypoints": []}, "waypoints"),
    ({"kind": "waypoints", "speed": 0.0}, "speed"),
    ({"waypoints": [1.0, 2.0]}, "waypoints"),
    ({"kind": "random_walk", "speed_max": 0.0}, "speed_max"),
    ({"time_constant": 0.0}, "time_constant"),
    ({"radius": -1.0}, "radius"),
    ({"sigma": -0.1}, "sigma"),
    ({"velocity": [1.0, 2.0]}, "velocity"),
    ({"kind": "spiral"}, "kind"),
    ({"loop": "yes"}, "loop"),
    ({"centre": [0.0, 0.0, 0.0]}, "centre"),
])
def test_config_errors_name_the_field(values, field):
    with pytest.raises(ConfigError) as err:
        tg.TargetMotionParams.from_mapping(values)
    assert err.value.field.split("[")[0] == f"mission.target_motion.{field}"


def test_direct_construction_is_validated_too_and_defaults_are_valid():
    with pytest.raises(ConfigError) as err:
        tg.TargetMotionParams(kind="random_walk", sigma=-1.0)
    assert err.value.field == "mission.target_motion.sigma"
    defaults = tg.TargetMotionParams()
    assert defaults.kind == "static" and not defaults.moving
    assert (defaults.speed, defaults.radius) == (1.0, 20.0)
    for kind in tg.MOTION_KINDS:  # every kind runs on the defaults
        m = motion(kind=kind)
        assert np.all(np.isfinite([m.position(i) for i in range(0, 200, 9)]))
    params = tg.TargetMotionParams.from_mapping({"kind": "waypoints", "waypoints": [60, 50, 50], "loop": False})
    assert params.waypoints == (60.0, 50.0, 50.0)


# --- estimator ------------------------------------------------------------------------------------------

def test_benedict_bordner_and_the_stability_region():
    assert tg.benedict_bordner_kappa(0.5) == pytest.approx(1.0 / 6.0)
    assert tg.critical_kappa(0.5) == pytest.approx((1.0 - math.sqrt(0.5)) ** 2)
    assert tg.cv_stable(0.5, 1.0 / 6.0) and not tg.cv_stable(0.5, 0.0) and not tg.cv_stable(0.0, 0.1)
    assert not tg.cv_stable(1.5, 1.0) and tg.cv_stable(1.5, 0.9)
    for mu in np.linspace(-0.2, 2.2, 25):
        for kappa in np.linspace(-0.3, 4.3, 24):
            # the filter's error map (w, u) -> (w', u') on a target at rest at 0, built from two unit states
            columns = [np.concatenate(tg.cv_noncooperative_step(w[None], u[None], np.zeros((1, 1)), mu, kappa,
                                                                DT), axis=1)[0]
                       for w, u in ((np.ones(1), np.zeros(1)), (np.zeros(1), np.ones(1)))]
            radius = np.abs(np.linalg.eigvals(np.array(columns).T)).max()
            if abs(radius - 1.0) > 1e-9:  # off the boundary
                assert (radius < 1.0) == tg.cv_stable(mu, kappa), (mu, kappa, radius)
    critical = tg.critical_kappa(0.5)  # from κ_c up the slowest pole stays at √(1 − μ); below it, it is slower
    for kappa in (0.02, 0.05, critical, 0.1, 1.0 / 6.0, 0.3):
        slowest = np.abs(np.roots([1.0, -(2.0 - 0.5 - kappa), 0.5])).max()
        assert slowest == pytest.approx(math.sqrt(0.5), abs=1e-6) if kappa >= critical else slowest > 0.8


def test_noise_gains_match_many_noncooperative_filters():
    noise = np.random.default_rng(11).standard_normal((400, 2000, 3))  # 2000 independent filters (rows)
    for kappa in (0.0, 0.05, 1.0 / 6.0):
        w, u = tg.cv_initial(noise[0])
        errors = []
        for s in noise[1:]:
            w, u = tg.cv_noncooperative_step(w, u, s, MU, kappa, DT)
            errors.append((w, u))
        position_errors = np.array([e[0] for e in errors[100:]])
        velocity_errors = np.array([e[1] for e in errors[100:]])
        position_gain, velocity_gain = tg.cv_noise_gains(MU, kappa, DT)
        assert position_errors.var() == pytest.approx(position_gain, rel=0.02)
        assert velocity_errors.var() == pytest.approx(velocity_gain, rel=0.03, abs=1e-12)


def ring(n: int):
    k = np.arange(n)
    return np.stack([(k - 1) % n, (k + 1) % n], axis=1), np.ones((n, 2), dtype=bool), np.full((n, 3), 1.0 / 3.0)


def test_kappa_zero_without_velocity_is_the_position_estimator_bit_for_bit():
    n = 27
    rows, mask, a = ring(n)
    generator = np.random.default_rng(4)
    m = motion(kind="circle", speed=1.5)
    s = m.position(0) + 0.5 * generator.standard_normal((n, 3))
    w_position = atc.initial_estimate(s)
    w_cv, u_cv = tg.cv_initial(s)
    w_alone, u_alone = tg.cv_initial(s)
    w_position_alone = atc.initial_estimate(s)
    for i in range(1, 120):
        s = m.position(i) + 0.5 * generator.standard_normal((n, 3))
        psi = atc.adapt_step(w_position, s, MU)
        w_position = atc.combine_step(psi, psi[rows], a, mask)
        psi_f, psi_u = tg.cv_adapt(tg.cv_predict(w_cv, u_cv, DT), u_cv, s, MU, 0.0, DT)
        assert np.array_equal(psi_f, psi)
        w_cv, u_cv = tg.cv_combine(psi_f, psi_u, psi_f[rows], psi_u[rows], a, mask)
        assert np.array_equal(w_cv, w_position) and not u_cv.any()
        w_alone, u_alone = tg.cv_noncooperative_step(w_alone, u_alone, s, MU, 0.0, DT)
        w_position_alone = atc.noncooperative_step(w_position_alone, s, MU)
        assert np.array_equal(w_alone, w_position_alone) and not u_alone.any()


def test_cv_combine_is_the_atc_combine_of_both_intermediates():
    generator = np.random.default_rng(2)
    psi_f, psi_u = generator.standard_normal((2, 4, 3))
    neighbor_f, neighbor_u = generator.standard_normal((2, 4, 2, 3))
    mask = np.array([[True, True], [True, False], [False, False], [False, True]])
    a = np.array([[0.4, 0.3, 0.3], [0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.5]])
    w, u = tg.cv_combine(psi_f, psi_u, neighbor_f, neighbor_u, a, mask)
    assert np.array_equal(w, atc.combine_step(psi_f, neighbor_f, a, mask))
    assert np.array_equal(u, atc.combine_step(psi_u, neighbor_u, a, mask))


@pytest.mark.parametrize("kappa", [0.05, tg.critical_kappa(MU), 1.0 / 6.0, 0.5])
def test_converges_with_zero_lag_on_a_constant_velocity_target(kappa):
    n = 9
    rows, mask, a = ring(n)
    velocity = np.array([1.5, -0.8, 0.3])
    m = motion(kind="linear", velocity=tuple(velocity))
    w, u = tg.cv_initial(np.broadcast_to(m.position(0), (n, 3)) + np.linspace(-3.0, 3.0, n)[:, None])
    w_alone, u_alone = tg.cv_initial(np.broadcast_to(m.position(0), (n, 3)))
    w_position = atc.initial_estimate(np.broadcast_to(m.position(0), (n, 3)))
    for i in range(1, 300):
        s = np.broadcast_to(m.position(i), (n, 3))
        psi_f, psi_u = tg.cv_adapt(tg.cv_predict(w, u, DT), u, s, MU, kappa, DT)
        w, u = tg.cv_combine(psi_f, psi_u, psi_f[rows], psi_u[rows], a, mask)
        w_alone, u_alone = tg.cv_noncooperative_step(w_alone, u_alone, s, MU, kappa, DT)
        psi = atc.adapt_step(w_position, s, MU)
        w_position = atc.combine_step(psi, psi[rows], a, mask)
    truth, truth_velocity = m.state(299)
    for estimate, rate in ((w, u), (w_alone, u_alone)):
        np.testing.assert_allclose(estimate, np.broadcast_to(truth, (n, 3)), atol=1e-8)
        np.testing.assert_allclose(rate, np.broadcast_to(truth_velocity, (n, 3)), atol=1e-8)
        assert abs(tg.tracking_lag(estimate, truth, truth_velocity)) < 1e-8
    expected_lag = tg.position_estimator_lag(MU, float(np.linalg.norm(velocity)), DT)  # what `position` does
    assert tg.tracking_lag(w_position, truth, truth_velocity) == pytest.approx(expected_lag, rel=1e-9)


def test_constant_velocity_beats_position_on_a_fast_noisy_target():
    n, steps, settle = 27, 700, 150
    rows, mask, a = ring(n)
    m = motion(kind="linear", velocity=(1.5, 0.0, 0.0))
    generator = np.random.default_rng(8)
    kappa = tg.benedict_bordner_kappa(MU)
    msd = {"position": [], "constant_velocity": []}
    for i in range(steps):
        truth = m.position(i)
        s = truth + 0.5 * generator.standard_normal((n, 3))
        if i == 0:
            w_position, (w, u) = atc.initial_estimate(s), tg.cv_initial(s)
            continue
        psi = atc.adapt_step(w_position, s, MU)
        w_position = atc.combine_step(psi, psi[rows], a, mask)
        psi_f, psi_u = tg.cv_adapt(tg.cv_predict(w, u, DT), u, s, MU, kappa, DT)
        w, u = tg.cv_combine(psi_f, psi_u, psi_f[rows], psi_u[rows], a, mask)
        if i >= settle:
            msd["position"].append(metrics.mean_square_deviation(w_position, truth))
            msd["constant_velocity"].append(metrics.mean_square_deviation(w, truth))
    assert np.mean(msd["constant_velocity"]) < 0.7 * np.mean(msd["position"])  # measured 0.089 vs 0.166 m²


# --- pursuit and metrics --------------------------------------------------------------------------------

def test_pursuit_velocity_adds_the_estimate_over_alpha():
    position = np.array([[0.0, 0.0, 0.0], [49.0, 50.0, 50.0], [50.0, 50.0, 50.0]])
    w_food = np.broadcast_to(CENTRE, (3, 3))
    u_food = np.array([[1.2, 0.0, 0.0], [0.0, 0.6, 0.0], [0.0, 0.0, -0.4]])
    base = zones.foraging_velocity(position, w_food, 5.0)
    np.testing.assert_allclose(tg.pursuit_velocity(position, w_food, u_food, 5.0, 1.0), base + u_food)
    np.testing.assert_allclose(tg.pursuit_velocity(position, w_food, u_food, 5.0, 2.0), base + u_food / 2.0)
    np.testing.assert_allclose(tg.pursuit_velocity(position, w_food, u_food, 5.0, 2.0)[2], [0.0, 0.0, -0.2])
    assert np.array_equal(tg.pursuit_velocity(position, w_food, u_food, 5.0, 0.0), base)  # α = 0: no v^a at all
    assert np.array_equal(tg.pursuit_velocity(position, w_food, np.zeros((3, 3)), 5.0, 1.0), base)
    np.testing.assert_allclose(np.linalg.norm(base[0]), 1.0)


def test_tracking_lag_and_other_metrics():
    truth, velocity = np.array([10.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    behind = np.array([[9.7, 0.4, 0.0], [9.7, -0.4, 0.0], [9.4, 0.0, 0.3]])
    assert tg.tracking_lag(behind, truth, velocity) == pytest.approx(0.4)
    assert tg.tracking_lag(2 * truth - behind, truth, velocity) == pytest.approx(-0.4)
    assert tg.tracking_lag(behind, truth, np.zeros(3)) == 0.0
    assert tg.cross_track_error(behind, truth, velocity) == pytest.approx(math.sqrt((0.16 + 0.16 + 0.09) / 3))
    assert tg.cross_track_error(behind, truth, np.zeros(3)) == pytest.approx(
        math.sqrt(metrics.mean_square_deviation(behind, truth)))
    assert tg.velocity_msd(np.array([[2.0, 0.3, 0.0], [2.0, 0.0, -0.4]]), velocity) == pytest.approx(0.125)
    assert tg.position_estimator_lag(0.5, 1.5, 0.2) == pytest.approx(0.3)
