"""The step-response CLI and the controller comparison (thesis §5.1, SPEC §8.4–§8.5).

Bounds measured with the default gains (K = 5, K_i = 1, geometric ω_n = 14 rad/s, ζ = 0.7; see
docs/figures/controllers/controller_comparison.md), with margin.
"""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from fishuav_dynamics import QuadrotorParams, simulate
from fishuav_dynamics import step_response as sr
from fishuav_dynamics.core.wind import WindModel, WindParams

WIND = (5.0, 0.0, 0.0)  # m/s, ENU
K_D = 0.1  # N s/m


def hover_in_wind(mode: str, controller: str, duration: float):
    params = QuadrotorParams(mode=mode, controller=controller, linear_drag=K_D)
    return simulate(params, v_cmd=(0.0, 0.0, 0.0), duration=duration, sample_dt=0.01, wind=WIND)


def test_cli_exits_2_naming_the_field_for_geometric_without_the_rigid_body(tmp_path):
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "fishuav_dynamics.step_response", "--out", str(out),
                             "--controller", "geometric", "--mode", "reduced"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert "vehicle.controller" in result.stderr and "full" in result.stderr
    assert not out.exists()


@pytest.mark.parametrize(("args", "field"), [(["--drag", "-1"], "vehicle.linear_drag"),
                                             (["--wind", "5,0,0", "--gust-std", "-1"], "world.wind.gust_std")])
def test_cli_exits_2_on_out_of_range_values(tmp_path, capsys, args, field):
    assert sr.main(["--out", str(tmp_path / "out"), *args]) == 2
    assert field in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_cli_keeps_the_thesis_file_names_and_tags_other_settings(tmp_path):
    assert sr.main(["--out", str(tmp_path), "--duration", "0.5"]) == 0
    assert sr.main(["--out", str(tmp_path), "--duration", "0.5", "--mode", "full", "--controller", "geometric",
                    "--wind", "5,0,0", "--gust-std", "1", "--step", "2,0,0"]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    tag = "full_geometric_step2_0_0_wind5_0_0_gust1"
    assert names == sorted([f"fig5_1_angular_rates_{t}.png" for t in ("reduced", tag)]
                           + [f"fig5_2_velocity_control_{t}.png" for t in ("reduced", tag)]
                           + [f"step_response_{t}.csv" for t in ("reduced", tag)])
    assert sr.run_tag("reduced", wind=WIND, drag=0.1) == "reduced_wind5_0_0"  # k_D 0.1 is the wind default
    assert sr.run_tag("reduced", wind=WIND, drag=0.3) == "reduced_wind5_0_0_drag0.3"


@pytest.mark.parametrize("mode", ["reduced", "full"])
def test_thesis_p_loop_leaves_the_spec_steady_error_in_wind(mode):
    # SPEC §8.4: k_D |w| / (m K) = 0.1 * 5 / (0.5 * 5) = 0.2 m/s. Exactly, the drag acts on v - w with the
    # vehicle drifting at e, so K e = (k_D/m)(|w| - e): e = k_D |w| / (m K + k_D) = 0.1923 m/s.
    traj = hover_in_wind(mode, "thesis", 20.0)
    drift = traj.velocity[traj.t >= 15.0, 0].mean()
    assert drift == pytest.approx(0.2, rel=0.05)
    assert drift == pytest.approx(K_D * 5.0 / (0.5 * 5.0 + K_D), abs=1e-3)


@pytest.mark.parametrize(("mode", "controller"), [("reduced", "thesis_pi"), ("full", "thesis_pi"),
                                                  ("full", "geometric")])
def test_velocity_integral_removes_the_steady_error_in_wind(mode, controller):
    # measured: below 0.01 m/s after 15 s (K_i = 1: integral time constant K/K_i = 5 s)
    traj = hover_in_wind(mode, controller, 30.0)
    late = traj.t >= 25.0
    assert np.linalg.norm(traj.velocity[late], axis=1).max() < 0.01
    assert not traj.saturated.any()


# measured on the 2 m/s east step (12 s): overshoot 1.7 / 5.4 / 4.5 %, 2 % settling 0.89 / 5.79 / 0.83 s
@pytest.mark.parametrize(("mode", "controller", "max_overshoot", "max_settling"),
                         [("reduced", "thesis_pi", 4.0, 1.5), ("full", "thesis_pi", 8.0, 7.5),
                          ("full", "geometric", 7.0, 1.5)])
def test_two_metre_per_second_step_settles(mode, controller, max_overshoot, max_settling):
    case = next(c for c in sr.CASES if c.name == "step_2")
    traj = sr.fly_case(case, mode, controller)
    m = sr.step_metrics(traj.t, traj.velocity[:, 0], 2.0)
    assert m["overshoot_pct"] < max_overshoot
    assert m["settling_time"] < max_settling
    assert np.abs(traj.velocity[-1] - (2.0, 0.0, 0.0)).max() < 0.04
    assert not traj.saturated.any()


def test_gust_function_follows_the_wind_model_interval_by_interval():
    params = WindParams(mean=WIND, gust_std=1.0, gust_time_constant=2.0)
    reference = WindModel(params, 7, integrator_step=1e-3, hold_interval=0.2)
    wind = sr.wind_function(WIND, 1.0, 1.0, 1e-3, seed=7, time_constant=2.0)
    for i in range(5):
        expected = reference.interval(i, [0])[0]
        for j in (0, 1, 137, 199):
            assert np.array_equal(wind(0.2 * i + j * 1e-3), expected[j])
    assert sr.wind_function(WIND, 0.0, 1.0, 1e-3) == WIND  # no gusts: a constant


def test_comparison_writes_figure_table_and_csv(tmp_path):
    cases = (sr.Case("step_2", "2 m/s step", (2.0, 0.0, 0.0), 1.0),
             sr.Case("wind", "gusty hover", (0.0, 0.0, 0.0), 1.0, WIND, 1.0, K_D))
    pairs = (("reduced", "thesis"), ("full", "geometric"))
    results = sr.compare(cases=cases, pairs=pairs)
    sr.plot_comparison(results, cases, tmp_path / "c.png")
    (tmp_path / "c.md").write_text(sr.comparison_markdown(results, cases, QuadrotorParams()))
    sr.write_comparison_csv(results, cases, tmp_path / "c.csv")
    assert (tmp_path / "c.png").stat().st_size > 10_000
    md = (tmp_path / "c.md").read_text()
    assert "| full | geometric |" in md and "## gusty hover" in md
    rows = list(csv.DictReader((tmp_path / "c.csv").open()))
    assert [(r["case"], r["mode"], r["controller"], r["axis"]) for r in rows] == [
        ("step_2", "reduced", "thesis", "x"), ("step_2", "full", "geometric", "x"),
        ("wind", "reduced", "thesis", "xyz"), ("wind", "full", "geometric", "xyz")]
    assert all(float(r["rms_error_mps"]) > 0 for r in rows[2:])
    assert all(r["rise_time_s"] for r in rows[:2])
