"""The compiled decide pass (core/decide.py) equals the NumPy decide phase bit for bit (issue 16).

``agent.decide_phase`` dispatches to ``decide.decide_rows`` for the configurations ``decide.covers`` names;
``agent.decide_phase_numpy`` is the exact oracle. Every new memory field and the command must be
``np.array_equal`` with equal signs of zero and dtypes, on random fleets with masked / padded neighbour slots,
agents with no neighbours and nothing sensed, first steps, no attacker, K = 1 and K = 3 attackers, every weight
rule, the guard on and off, occlusion flags, signed zeros and distance ties; and whole engine runs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fishuav_swarm.config import load_config
from fishuav_swarm.core import agent, decide
from fishuav_swarm.core.params import SwarmParams
from fishuav_swarm.engine.reference import ReferenceEngine


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Equal values, NaNs, dtypes and shapes, and equal signs of zero."""
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind != "f":
        return bool(np.array_equal(a, b))
    return bool(np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)))


def _assert_same_decision(args: tuple, obstacles: object = None, world: object = None) -> None:
    memory, command = agent.decide_phase(*args, obstacles, world)
    memory_np, command_np = agent.decide_phase_numpy(*args, obstacles, world)
    bad = [f.name for f in dataclasses.fields(memory) if not _same(getattr(memory, f.name), getattr(memory_np, f.name))]
    assert not bad, f"fields differ: {bad}"
    assert _same(command, command_np)


def _sprinkle_zeros(generator: np.random.Generator, values: np.ndarray, share: float = 0.15) -> np.ndarray:
    """Replace a share of the entries by +0.0 or -0.0 (signs of zero must survive the kernel)."""
    hit = generator.random(values.shape) < share
    zeros = np.where(generator.random(values.shape) < 0.5, -0.0, 0.0)
    return np.where(hit, zeros, values)


def _random_case(seed: int, batch: int, width: int, slots: int, has_attacker: bool, padded_sensed: bool,
                 visibility: bool, grid: bool, mode: str = "random") -> tuple:
    """Random decide inputs: positions in a 40 m box (on a 3 m grid for ties), estimates near them.

    ``mode`` "zeros": every intermediate ψ (own and neighbours') is +0.0 or -0.0, so the combine's signs of zero
    show; "perpendicular": the attackers 15 m away (Zones II/III) with v^p almost perpendicular to x − w^p, so
    the sign of (v^p)ᵀ(x − w^p) depends on the summation order.
    """
    g = np.random.default_rng(seed)
    if grid:
        position = g.integers(0, 8, (batch, 3)).astype(float) * 3.0
    else:
        position = g.uniform(0.0, 40.0, (batch, 3))
    step = np.where(g.random(batch) < 0.25, 0, g.integers(1, 50, batch)).astype(np.int64)

    def near(shape: tuple[int, ...], spread: float) -> np.ndarray:
        base = position.reshape((batch,) + (1,) * (len(shape) - 2) + (3,))
        return _sprinkle_zeros(g, np.broadcast_to(base, shape) + g.normal(0.0, spread, shape))

    v_command = _sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, 3)), 0.3)
    special = g.integers(0, 6, batch)  # heading cases: at rest, straight up, food on top of the agent
    v_command[special == 0] = 0.0
    v_command[special == 1] = (0.0, 0.0, 1.5)
    w_attacker = near((batch, slots, 3), 12.0)
    memory = agent.AgentMemory(
        step=step, w_food=near((batch, 3), 20.0), w_attacker=w_attacker,
        w_attacker_prev=near((batch, slots, 3), 12.0), v_global=_sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, 3)), 0.3),
        v_attacker=g.normal(0.0, 1.0, (batch, slots, 3)), v_command=v_command, w_food_noncoop=near((batch, 3), 20.0),
        w_attacker_noncoop=near((batch, slots, 3), 12.0), zone=g.integers(1, 5, batch).astype(np.int64),
        u_food=np.zeros((batch, 3)), u_food_noncoop=np.zeros((batch, 3)))
    if has_attacker:
        direction = _sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, slots, 3)))
        distance = g.uniform(0.0, 25.0, (batch, slots))
    else:
        direction = distance = None
    observation = agent.Observation(
        position=position, velocity=_sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, 3))),
        food_direction=_sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, 3))), food_distance=g.uniform(0.0, 60.0, batch),
        degree=g.integers(1, width + 3, batch).astype(np.int64), attacker_direction=direction,
        attacker_distance=distance, food_visible=g.random(batch) < 0.7 if visibility else None,
        attacker_visible=(g.random((batch, slots)) < 0.7 if visibility and has_attacker else None))
    psi_attacker = near((batch, slots, 3), 12.0)
    psi_food = near((batch, 3), 20.0)
    psi_food[special == 2] = position[special == 2]
    own = agent.ExchangePayload(psi_food=psi_food, psi_attacker=psi_attacker,
                                psi_velocity=_sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, 3)), 0.3),
                                position=position.copy(), velocity=observation.velocity.copy(),
                                degree=observation.degree.copy())
    neighbor_mask = g.random((batch, width)) < 0.6
    neighbor_mask[g.random(batch) < 0.2] = False  # agents with no neighbours
    neighbor_position = np.broadcast_to(position[:, None, :], (batch, width, 3)) + g.normal(0.0, 6.0, (batch, width, 3))
    neighbor_position[g.random((batch, width)) < 0.05] = position[0]  # on top of agent 0 (d = 0 for row 0)
    neighbors = agent.ExchangePayload(
        psi_food=near((batch, width, 3), 20.0), psi_attacker=near((batch, width, slots, 3), 12.0),
        psi_velocity=_sprinkle_zeros(g, g.normal(0.0, 1.0, (batch, width, 3)), 0.3), position=neighbor_position,
        velocity=g.normal(0.0, 1.0, (batch, width, 3)),
        degree=g.integers(1, width + 4, (batch, width)).astype(np.int64))
    pool = max(1, 3 * batch)
    if grid:
        pool_positions = g.integers(0, 12, (pool, 3)).astype(float) * 3.0
    else:
        pool_positions = g.uniform(-10.0, 50.0, (pool, 3))
    pool_velocities = _sprinkle_zeros(g, g.normal(0.0, 1.0, (pool, 3)))
    pool_ids = g.permutation(pool).astype(np.int64)
    sensed_width = int(g.integers(0, min(pool, 40) + 1))
    rows = g.integers(0, pool, (batch, sensed_width)).astype(np.int64)
    sensed_mask = g.random((batch, sensed_width)) < 0.8
    sensed_mask[g.random(batch) < 0.15] = False  # nothing sensed
    if mode == "zeros":
        for payload in (own, neighbors):
            for name in ("psi_food", "psi_attacker", "psi_velocity"):
                value = getattr(payload, name)
                value[...] = np.where(g.random(value.shape) < 0.5, -0.0, 0.0)
    if mode == "perpendicular":
        offset = g.normal(0.0, 1.0, (batch, slots, 3))
        offset *= 15.0 / np.linalg.norm(offset, axis=-1, keepdims=True)
        psi_attacker[...] = position[:, None, :] - offset
        velocity = g.normal(0.0, 1.0, (batch, slots, 3))
        velocity[..., 2] = -(velocity[..., 0] * offset[..., 0] + velocity[..., 1] * offset[..., 1]) / offset[..., 2]
        memory.w_attacker[...] = psi_attacker - 0.2 * velocity  # v^p = (w^p - w^p_prev) / Δt ≈ velocity
        neighbor_mask[g.random(batch) < 0.7] = False
    sensed = agent.SensedUAVs(ids=pool_ids, positions=pool_positions, velocities=pool_velocities, mask=sensed_mask,
                              rows=rows)
    if padded_sensed:
        sensed = sensed.padded()
    return memory, observation, own, neighbors, neighbor_mask, sensed


RULES = ("metropolis", "uniform", "relative_degree")


@pytest.mark.parametrize("slots,has_attacker", [(1, True), (3, True), (1, False), (3, False)])
@pytest.mark.parametrize("batch", [1, 2, 27])
def test_compiled_decide_equals_numpy(slots: int, has_attacker: bool, batch: int) -> None:
    for seed in range(40):
        g = np.random.default_rng(1000 * seed + 7 * batch + slots)
        width = int(g.choice([1, 3, 8, 13, 30]))
        case = _random_case(seed, batch, width, slots, has_attacker, padded_sensed=bool(seed % 2),
                            visibility=seed % 3 == 0, grid=seed % 4 == 1)
        params = dataclasses.replace(SwarmParams(), combination_rule=RULES[seed % 3],
                                     separation_guard=seed % 5 != 4,
                                     arrival_radius=0.0 if seed % 7 == 3 else 5.0,
                                     separation_radius=30.0 if seed % 6 == 2 else 4.0)
        assert decide.covers(params, *case)
        _assert_same_decision(case + (params,))


@pytest.mark.parametrize("mode", ["zeros", "perpendicular"])
@pytest.mark.parametrize("batch", [1, 27])
def test_compiled_decide_signed_zeros_and_order(mode: str, batch: int) -> None:
    for seed in range(40):
        for slots in (1, 3):
            case = _random_case(seed, batch, 1 + seed % 9, slots, True, padded_sensed=False, visibility=False,
                                grid=False, mode=mode)
            _assert_same_decision(case + (dataclasses.replace(SwarmParams(), combination_rule=RULES[seed % 3]),))


@pytest.mark.parametrize("width", [0, 129, 300])
def test_compiled_decide_wide_neighbour_slots(width: int) -> None:
    """Metropolis' Σ a_lk over more than 128 slots (NumPy's pairwise halves) and a zero-width neighbour axis."""
    for seed in range(6):
        case = _random_case(seed, 3, width, 2, True, padded_sensed=False, visibility=False, grid=False)
        if width:
            case[4][:] = np.random.default_rng(seed).random((3, width)) < 0.9
        for rule in RULES:
            _assert_same_decision(case + (dataclasses.replace(SwarmParams(), combination_rule=rule),))


def test_row_sum_is_numpy_sum() -> None:
    g = np.random.default_rng(5)
    for count in list(range(0, 140)) + [255, 256, 257, 1000, 1031, 5000]:
        for rows in (1, 3):
            values = g.standard_normal((rows, count)) * 10.0 ** g.integers(-6, 6, (rows, count))
            for case in (values, _sprinkle_zeros(g, values, 0.6), np.where(g.random((rows, count)) < 0.5, -0.0, 0.0)):
                assert _same(decide.row_sum(case), case.sum(axis=-1))


def test_uncovered_configurations_take_the_numpy_path() -> None:
    case = _random_case(3, 4, 5, 1, True, padded_sensed=False, visibility=False, grid=False)
    for changes in ({"resilient_combine": True}, {"combination_rule": "nonsense"}):
        params = dataclasses.replace(SwarmParams(), **changes)
        assert not decide.covers(params, *case)
    with pytest.raises(ValueError):
        agent.decide_phase(*case, dataclasses.replace(SwarmParams(), combination_rule="nonsense"))


def _engine_run(scenario: str, steps: int, oracle: bool, monkeypatch: pytest.MonkeyPatch,
                overrides: dict | None = None) -> list[np.ndarray]:
    with monkeypatch.context() as patch:
        if oracle:
            patch.setattr(agent, "decide_phase", agent.decide_phase_numpy)
            patch.setattr(agent, "adapt_phase", agent.adapt_phase_numpy)
            patch.setattr(agent, "make_observation", agent.make_observation_numpy)
        engine = ReferenceEngine(load_config(scenario, overrides=overrides), "kinematic")
        out = []
        for _ in range(steps):
            record = engine.step()
            out += [record.commands, record.w_food, record.w_attacker, record.zone, record.positions]
    return out


@pytest.mark.parametrize("scenario,overrides", [("evade", None), ("pack", None), ("forage", None),
                                                ("forest", None), ("evade", {"swarm": {"n": 60}}),
                                                ("chase", {"swarm": {"combination_rule": "relative_degree"}})])
def test_engine_runs_equal_with_the_numpy_decide(scenario: str, overrides: dict | None,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _engine_run(scenario, 40, False, monkeypatch, overrides)
    slow = _engine_run(scenario, 40, True, monkeypatch, overrides)
    assert all(_same(a, b) for a, b in zip(fast, slow, strict=True))


def _assert_same_fields(fast: object, slow: object) -> None:
    bad = [f.name for f in dataclasses.fields(fast) if not _same(getattr(fast, f.name), getattr(slow, f.name))]
    assert not bad, f"fields differ: {bad}"


@pytest.mark.parametrize("slots,has_attacker", [(1, True), (3, True), (1, False), (2, False)])
@pytest.mark.parametrize("batch", [1, 27])
def test_compiled_adapt_and_observation_equal_numpy(slots: int, has_attacker: bool, batch: int) -> None:
    params = SwarmParams()
    for seed in range(40):
        memory, observation, *_ = _random_case(seed, batch, 3, slots, has_attacker, padded_sensed=False,
                                               visibility=seed % 3 == 0, grid=seed % 4 == 1,
                                               mode="zeros" if seed % 5 == 0 else "random")
        _assert_same_fields(agent.adapt_phase(memory, observation, params),
                            agent.adapt_phase_numpy(memory, observation, params))
        g = np.random.default_rng(seed)
        noise = _sprinkle_zeros(g, g.standard_normal((batch, 1 + slots, 4)))
        food = observation.position[0] if seed % 4 == 0 else g.uniform(0.0, 60.0, 3)  # d⁰ = 0 for agent 0
        attacker = None
        if has_attacker:
            attacker = g.uniform(0.0, 40.0, (slots, 3)) if slots > 1 or seed % 2 else g.uniform(0.0, 40.0, 3)
        visible = (g.random(batch) < 0.5, g.random((batch, slots)) < 0.5) if seed % 3 == 0 else (None, None)
        args = (observation.position, observation.velocity, observation.degree, food, attacker, noise, params,
                *visible)
        _assert_same_fields(agent.make_observation(*args), agent.make_observation_numpy(*args))


def test_mismatched_shapes_take_the_numpy_path() -> None:
    """The kernel reads rows without bounds checks: any array off its batched shape goes to NumPy instead."""
    case = list(_random_case(4, 3, 5, 2, True, padded_sensed=False, visibility=True, grid=False))
    params = SwarmParams()
    assert decide.covers(params, *case)
    memory, observation, own, neighbors, mask, sensed = case
    variants = [
        (0, dataclasses.replace(memory, w_attacker=memory.w_attacker[:, :1])),
        (1, dataclasses.replace(observation, attacker_distance=observation.attacker_distance[:, :1])),
        (1, dataclasses.replace(observation, food_visible=observation.food_visible[:2])),
        (2, dataclasses.replace(own, degree=own.degree[:, None])),
        (3, dataclasses.replace(neighbors, psi_attacker=neighbors.psi_attacker[:, :, :1])),
        (3, dataclasses.replace(neighbors, position=neighbors.position[:, :2])),
        (4, mask[:, :3]),
        (5, dataclasses.replace(sensed, rows=sensed.rows[:2])),
        (5, dataclasses.replace(sensed, velocities=sensed.velocities[:1])),
    ]
    for index, value in variants:
        changed = list(case)
        changed[index] = value
        assert not decide.covers(params, *changed)
    assert not decide.adapt_covers(params, dataclasses.replace(memory, v_global=memory.v_global[:1]), observation)
    assert decide.adapt_covers(params, memory, observation)
