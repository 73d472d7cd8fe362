"""The compiled float formatter writes ``repr(float)`` byte for byte, and the trajectory lines it assembles are
those of the object-array oracle (``outputs._trajectory_text_oracle``).

Values: random bit patterns (every magnitude, the uncovered ones go through ``repr``), normal and log-uniform
fleets of positions, decimals rounded to 0–7 places, halves and integers up to 2^53, powers of two and their
neighbours (the narrower interval below them), the positional / exponent boundaries at 1e-4 / 1e16, signed zeros,
NaN, ±inf, subnormals.
"""

from __future__ import annotations

import numpy as np
import pytest

from fishuav_swarm import float_text, outputs


def _assert_repr(values: np.ndarray) -> None:
    values = np.asarray(values, dtype=np.float64)
    got = float_text.float_text(values)
    want = [repr(v) for v in values.tolist()]
    bad = [(w, g) for w, g in zip(want, got, strict=True) if w != g]
    assert not bad, bad[:5]


def test_float_text_is_repr_on_random_bit_patterns():
    bits = np.random.default_rng(11).integers(0, 2**63, 200_000, dtype=np.int64)
    values = bits.view(np.float64)
    _assert_repr(np.concatenate([values, -values]))


@pytest.mark.parametrize("scale", [1e-9, 1e-3, 1.0, 30.0, 1e4, 1e12])
def test_float_text_is_repr_on_fleet_values(scale):
    rng = np.random.default_rng(int(scale * 1e9) % 2**32)
    values = rng.standard_normal(100_000) * scale
    _assert_repr(values)
    assert float_text.fast_cells(values).all() or scale < 1e-6  # the covered range holds such values


def test_float_text_is_repr_on_log_uniform_magnitudes():
    rng = np.random.default_rng(5)
    values = 10.0 ** rng.uniform(-30, 20, 200_000) * rng.choice([-1.0, 1.0], 200_000)
    _assert_repr(values)


def test_float_text_is_repr_on_short_decimals_and_integers():
    rng = np.random.default_rng(6)
    places = rng.integers(0, 8, 50_000).tolist()
    decimals = [round(v, p) for v, p in zip(rng.uniform(-1000, 1000, 50_000).tolist(), places, strict=True)]
    halves = np.arange(-20_000, 20_000) * 0.5
    big = rng.integers(0, 2**53, 20_000).astype(np.float64)
    _assert_repr(np.concatenate([decimals, halves, big, big + 0.5, np.arange(1, 200) * 0.1]))


def test_float_text_is_repr_at_powers_of_two_and_format_boundaries():
    powers = 2.0 ** np.arange(-1074, 1024)
    around = np.concatenate([powers, np.nextafter(powers, 0.0), np.nextafter(powers, np.inf)])
    edges = []
    with np.errstate(over="ignore"):  # the neighbour above the largest double is inf (kept: repr "inf")
        for edge in (1e-4, 1e-5, 9.999999999999999e-5, 1e15, 1e16, 9999999999999998.0, 2.0**52, 2.0**53, 5e-324,
                     2.2250738585072014e-308, 1.7976931348623157e308):
            edges += [edge, np.nextafter(edge, 0.0), np.nextafter(edge, np.inf)]
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 0.1, 0.2, 0.30000000000000004, 1 / 3, 2 / 3, 123.0, 1.5, 2.5]
    values = np.concatenate([around, edges, special])
    _assert_repr(np.concatenate([values, -values]))


def test_fast_cells_leaves_nan_inf_subnormal_and_huge_to_repr():
    fast = float_text.fast_cells(np.array([np.nan, np.inf, -np.inf, 5e-324, 1e300, 1e-300, 0.0, -0.0, 1.0]))
    assert fast.tolist() == [False] * 6 + [True] * 3


def _block(rng: np.random.Generator, steps: int, attackers: int, estimates: int) -> list:
    held = []
    for s in range(steps):
        b = int(rng.integers(0, 40))
        k = attackers
        floats = np.full((b + k, 9 + 3 * estimates), np.nan)
        floats[:b, :9] = rng.standard_normal((b, 9)) * 10.0 ** rng.integers(-6, 6, (b, 9))
        floats[:b, 9:] = rng.choice([0.0, -0.0, 1.25, np.nan], (b, 3 * estimates))
        floats[b:, :6] = rng.standard_normal((k, 6))
        literal = None
        if s % 4 == 1 and b:
            literal = np.zeros(floats.shape, dtype=bool)
            floats[0, 3:6] = np.nan
            literal[0, 3:5] = True  # two written as "nan", one empty
            floats[-1, 0] = rng.choice([np.inf, -np.inf, 1e300, 5e-324])
        held.append(outputs._Step(outputs._fmt(s * 0.2 + 1e-17 * (s == 2)), rng.permutation(1000)[:b], floats,
                                  literal, rng.integers(1, 5, b), k, []))
    return held


@pytest.mark.parametrize(("attackers", "estimates"), [(0, 1), (1, 1), (3, 3)])
def test_trajectory_text_is_the_object_array_oracle(attackers, estimates):
    rng = np.random.default_rng(attackers * 10 + estimates)
    held = _block(rng, 12, attackers, estimates)
    text = outputs._trajectory_text(held)
    assert text == outputs._trajectory_text_oracle(held)
    assert text.count("\r\n") == sum(len(s.floats) for s in held)


def test_fast_cells_is_where_shortest_digits_answers():
    bits = np.random.default_rng(12).integers(0, 2**64, 100_000, dtype=np.uint64, endpoint=False).view(np.float64)
    answered = np.array([float_text.shortest_digits(v)[0] for v in bits.tolist()])
    assert np.array_equal(float_text.fast_cells(bits), answered)
    assert 0 < answered.sum() < answered.size
