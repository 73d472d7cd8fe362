"""Our rigid body (mode ``full``) against RotorPy, an independent simulator, on open-loop rotor commands.

bench/rotorpy_check.py configures RotorPy's ``Multirotor`` with our vehicle and flies the same piecewise
constant rotor speeds in both (2 s each, from hover). RotorPy is a bench-only extra (not installed in CI):
without it these tests are skipped. Measured (bench/rotorpy_check.py): both agree to round-off, position
< 1e-12 m, attitude < 4e-13 deg, body rates < 5e-15 rad/s, on the single-axis and the combined manoeuvres;
the bounds here are about 10x that.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

pytest.importorskip("rotorpy")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import rotorpy_check as check  # noqa: E402

from fishuav_dynamics import QuadrotorParams  # noqa: E402

POSITION_M, ATTITUDE_DEG, RATE_RAD_S = 1e-11, 5e-12, 5e-14  # measured ~8e-13, 4e-13, 4e-15

PARAMS = QuadrotorParams()
NO_GYRO = dataclasses.replace(PARAMS, rotor_inertia=0.0)  # RotorPy has no rotor gyroscopic torque
MANOEUVRES = check.manoeuvres(PARAMS)


@pytest.fixture(scope="module")
def rotorpy_flights():
    """RotorPy's flights, each flown once: (manoeuvre, with the rotors' gyroscopic torque) -> Flight."""
    flights = {}
    for name in ("pitch doublet", check.COMBINED):
        flights[name, False] = check.fly_rotorpy(NO_GYRO, MANOEUVRES[name])
        flights[name, True] = check.fly_rotorpy(PARAMS, MANOEUVRES[name], rotor_inertia=PARAMS.rotor_inertia)
    return flights


def assert_agree(d: dict[str, float]) -> None:
    assert d["position_m"] < POSITION_M, d
    assert d["attitude_deg"] < ATTITUDE_DEG, d
    assert d["rate_rad_s"] < RATE_RAD_S, d


@pytest.mark.parametrize("name", ["pitch doublet", check.COMBINED])
def test_full_mode_agrees_with_rotorpy_to_round_off(rotorpy_flights, name):
    theirs = rotorpy_flights[name, False]
    assert check.excursion(theirs)["tilt_deg"] > 10.0  # the manoeuvre does tilt the vehicle
    assert_agree(check.differences(check.fly_ours(NO_GYRO, MANOEUVRES[name], "full"), theirs))


@pytest.mark.parametrize("name", ["pitch doublet", check.COMBINED])
def test_rotor_gyroscopic_torque_agrees_with_one_derived_in_flu(rotorpy_flights, name):
    """Our I_R q (Ω×e3) (FRD) against −Ω × h_R added to RotorPy in FLU: the sign and size agree."""
    assert_agree(check.differences(check.fly_ours(PARAMS, MANOEUVRES[name], "full"), rotorpy_flights[name, True]))


def test_single_axis_is_exact_in_the_euler_angle_modes(rotorpy_flights):
    theirs = rotorpy_flights["pitch doublet", False]
    for mode in ("reduced", "thesis_full"):
        assert_agree(check.differences(check.fly_ours(NO_GYRO, MANOEUVRES["pitch doublet"], mode), theirs))


def test_the_check_sees_the_model_differences_on_the_combined_manoeuvre(rotorpy_flights):
    """thesis_full's Euler-rate equations, and leaving out the rotors' gyroscopic torque, are centimetres
    and degrees off after 2 s of a ±2 % manoeuvre: the check is sensitive to both."""
    commands = MANOEUVRES[check.COMBINED]
    thesis = check.differences(check.fly_ours(NO_GYRO, commands, "thesis_full"), rotorpy_flights[check.COMBINED, False])
    assert thesis["position_m"] > 0.05 and thesis["attitude_deg"] > 0.5, thesis
    gyro = check.differences(check.fly_ours(PARAMS, commands, "full"), rotorpy_flights[check.COMBINED, False])
    assert gyro["position_m"] > 0.05 and gyro["attitude_deg"] > 0.5, gyro
