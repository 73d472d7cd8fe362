"""The fleet's pose and odometry velocity in bulk (``fleet_frames``) against their NumPy oracles, bit for bit.

``world_pose`` = ``frames.world_state(..., body_rates=False)`` and ``odometry_velocity`` (through
``codecs.odometry_velocity``) = ``codecs.odometry_velocity_numpy``: equal values, equal signs of zero, equal NaN
positions, on random states of every plant layout, exact zeros, ±π/2 pitch, flown vehicles and engine runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from fishuav_dynamics import VehicleBatch
from fishuav_dynamics.core import fleet_frames, frames
from fishuav_dynamics.core.params import QuadrotorParams
from fishuav_msgs_py import codecs
from fishuav_swarm.config import load_config
from fishuav_swarm.engine import reference
from fishuav_swarm.engine.reference import ReferenceEngine

MODES = ("reduced", "thesis_full", "full")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return (a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
            and np.array_equal(np.signbit(a), np.signbit(b)))


def _plants(rng: np.random.Generator, mode: str, trials: int = 120):
    """Random plant states (N, 13) of ``mode``'s layout: scales from mm to km, exact and signed zeros, roll ≡ 0,
    pitch on ±π/2 and yaw on ±π."""
    for trial in range(trials):
        n = int(rng.choice([1, 2, 3, 5, 16, 27, 64]))
        plant = rng.standard_normal((n, 13)) * rng.choice([1e-3, 1.0, 10.0, 1e3])
        if trial % 3 == 0:
            plant[:, 6] = 0.0  # the reduced model's roll
            plant[:, 9] = 0.0
        if trial % 4 == 0:
            plant[rng.random((n, 13)) < 0.3] = rng.choice([0.0, -0.0])
        if trial % 5 == 0:
            plant[:, 7] = rng.choice([0.0, -0.0, np.pi / 2, -np.pi / 2, np.pi], n)
            plant[:, 8] = rng.choice([0.0, -0.0, np.pi, -np.pi, np.pi / 2], n)
        if mode == frames.RIGID_BODY_MODE:
            quaternion = plant[:, 6:10]
            quaternion[np.linalg.norm(quaternion, axis=1) == 0.0, 0] = 1.0
            if trial % 2:
                quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
        yield plant


@pytest.mark.parametrize("mode", MODES)
def test_world_pose_equals_world_state(mode: str) -> None:
    rng = np.random.default_rng(41)
    for plant in _plants(rng, mode):
        fast = fleet_frames.world_pose(plant, mode)
        slow = frames.world_state(plant, mode, body_rates=False)
        assert fast.keys() == slow.keys()
        assert all(_same(fast[k], slow[k]) for k in slow)


@pytest.mark.parametrize("mode", MODES)
def test_world_state_with_body_rates_equals_world_state(mode: str) -> None:
    rng = np.random.default_rng(45)
    for plant in _plants(rng, mode):
        fast = fleet_frames.world_state(plant, mode)
        slow = frames.world_state(plant, mode)
        assert fast.keys() == slow.keys() and "body_rates" in fast
        assert all(_same(fast[k], slow[k]) for k in slow)
    empty = np.zeros((0, 13))
    assert all(_same(a, b) for a, b in zip(fleet_frames.world_state(empty, mode).values(),
                                           frames.world_state(empty, mode).values(), strict=True))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("mode", MODES)
def test_non_finite_body_rates_take_the_numpy_path(mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(46)
    plant = rng.standard_normal((5, 13))
    plant[:, 6:10] /= np.linalg.norm(plant[:, 6:10], axis=1, keepdims=True)
    plant[1, 9], plant[2, 10], plant[3, 11], plant[4, 12] = np.nan, np.inf, -np.nan, -np.inf
    slow = frames.world_state(plant, mode)
    calls = []
    real = frames.world_state
    monkeypatch.setattr(frames, "world_state", lambda *a, **k: calls.append(a) or real(*a, **k))
    fast = fleet_frames.world_state(plant, mode)
    assert calls  # the oracle made it
    assert all(_same(fast[k], slow[k]) for k in slow)
    finite = rng.standard_normal((5, 13))
    finite[:, 6:10] /= np.linalg.norm(finite[:, 6:10], axis=1, keepdims=True)
    calls.clear()
    fleet_frames.world_state(finite, mode)
    assert not calls  # a finite fleet: the compiled rows


@pytest.mark.parametrize("mode", MODES)
def test_odometry_velocity_equals_the_numpy_codec(mode: str) -> None:
    rng = np.random.default_rng(42)
    for plant in _plants(rng, mode):
        state = frames.world_state(plant, mode, body_rates=False)
        velocity = state["velocity"]
        for euler in (state["euler"], rng.uniform(-4.0, 4.0, velocity.shape), np.zeros_like(velocity)):
            assert _same(codecs.odometry_velocity(velocity, euler), codecs.odometry_velocity_numpy(velocity, euler))
        zeros = np.where(rng.random(velocity.shape) < 0.5, 0.0, -0.0)
        assert _same(codecs.odometry_velocity(zeros, state["euler"]),
                     codecs.odometry_velocity_numpy(zeros, state["euler"]))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_non_finite_and_other_shapes_take_the_numpy_path() -> None:
    rng = np.random.default_rng(43)
    plant = rng.standard_normal((6, 13))
    plant[1, 0], plant[2, 4], plant[3, 7], plant[4, 8] = np.nan, np.inf, np.nan, -np.inf
    for mode in MODES:
        fast, slow = fleet_frames.world_pose(plant, mode), frames.world_state(plant, mode, body_rates=False)
        assert all(_same(fast[k], slow[k]) for k in slow)
    one = plant[0]  # a single state (13,) and a stack (2, 3, 13)
    for shaped in (one, rng.standard_normal((2, 3, 13))):
        fast, slow = fleet_frames.world_pose(shaped), frames.world_state(shaped, body_rates=False)
        assert all(_same(fast[k], slow[k]) for k in slow)
    velocity, euler = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    velocity[1, 2], velocity[3, 0] = np.nan, np.inf
    assert _same(codecs.odometry_velocity(velocity, euler), codecs.odometry_velocity_numpy(velocity, euler))
    for v, e in ((velocity[0], euler[0]), (velocity[:2, None], euler[:2, None]), (velocity, euler[0])):
        assert _same(codecs.odometry_velocity(v, e), codecs.odometry_velocity_numpy(v, e))
    euler[2, 1] = np.nan  # a quaternion the decoder refuses: the same error
    with pytest.raises(codecs.CodecError):
        codecs.odometry_velocity_numpy(velocity, euler)
    with pytest.raises(codecs.CodecError):
        codecs.odometry_velocity(velocity, euler)


@pytest.mark.parametrize("mode", MODES)
def test_flown_vehicles_pose_and_odometry(mode: str) -> None:
    rng = np.random.default_rng(44)
    params = QuadrotorParams(mode=mode)
    fleet = VehicleBatch.hover(params, rng.normal(scale=5, size=(27, 3)), rng.uniform(-3, 3, 27))
    for _ in range(10):
        fleet.hold(rng.uniform(-6, 6, size=(27, 3)), 0.2)  # beyond the tilt limit: saturated attitudes
        fast, slow = fleet.world(body_rates=False), frames.world_state(fleet.plant, mode, body_rates=False)
        assert all(_same(fast[k], slow[k]) for k in slow)
        rates, rates_slow = fleet.world(), frames.world_state(fleet.plant, mode)
        assert rates.keys() == rates_slow.keys() and all(_same(rates[k], rates_slow[k]) for k in rates_slow)
        assert _same(codecs.odometry_velocity(fast["velocity"], fast["euler"]),
                     codecs.odometry_velocity_numpy(slow["velocity"], slow["euler"]))


def _dynamic_run(scenario: str, steps: int, oracle: bool, monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    with monkeypatch.context() as patch:
        if oracle:
            patch.setattr(fleet_frames, "world_pose",
                          lambda plant, mode="reduced": frames.world_state(plant, mode, body_rates=False))
            patch.setattr(reference, "odometry_velocity", codecs.odometry_velocity_numpy)
        engine = ReferenceEngine(load_config(scenario, overrides={"swarm": {"n": 9}}), "dynamic")
        out = []
        for _ in range(steps):
            record = engine.step()
            out += [record.positions, record.velocities, record.commands]
        out += [engine.vehicles.plant, engine.vehicles.control, engine.vehicles.rotor_speeds]
    return out


@pytest.mark.parametrize("scenario", ["evade", "pack"])
def test_engine_runs_equal_with_the_numpy_pose_and_odometry(scenario: str, monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _dynamic_run(scenario, 40, False, monkeypatch)
    slow = _dynamic_run(scenario, 40, True, monkeypatch)
    assert all(_same(a, b) for a, b in zip(fast, slow, strict=True))


def test_finite_fleets_take_the_compiled_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The comparisons above would pass on a path that always fell back: finite fleets must not reach the oracles."""
    rng = np.random.default_rng(45)

    def refuse(*args, **kwargs):
        raise AssertionError("oracle called")

    states = {mode: [frames.world_state(p, mode, body_rates=False) for p in _plants(rng, mode, 12)] for mode in MODES}
    plants = {mode: list(_plants(np.random.default_rng(46), mode, 12)) for mode in MODES}
    monkeypatch.setattr(frames, "world_state", refuse)
    for mode in MODES:
        for plant in plants[mode]:
            fleet_frames.world_pose(plant, mode)
        for state in states[mode]:
            fleet_frames.odometry_velocity(state["velocity"], state["euler"], refuse)
