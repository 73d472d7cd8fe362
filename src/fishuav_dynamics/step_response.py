"""Single-vehicle step response, thesis §5.1: Fig 5.1 (angular rates) and Fig 5.2 (velocity control).

From hover, the vehicle is commanded ẋ_d = ẏ_d = ż_d = 0.4 m/s (world ENU) and flown with
:func:`fishuav_dynamics.simulate` (RK4, h = 1 ms, controllers every h; SPEC §1–§2).

    python -m fishuav_dynamics.step_response --out DIR [--mode reduced|full|thesis_full]
        [--controller thesis|thesis_pi|geometric] [--step VX,VY,VZ] [--wind WX,WY,WZ [--gust-std S]]
        [--drag K_D] [--seed N] [--duration 12]
    python -m fishuav_dynamics.step_response --compare DIR

The first form writes ``DIR/fig5_1_angular_rates_<tag>.png``, ``DIR/fig5_2_velocity_control_<tag>.png``
and ``DIR/step_response_<tag>.csv`` (every sample: position, velocity, Euler angles, body rates, rotor
speeds, saturation flag) and logs rise time, overshoot and settling time per commanded axis (and the
velocity error over the last half in wind). ``<tag>`` is the mode for the thesis case (thesis controller,
0.4 m/s step, still air), otherwise the mode followed by what differs: controller, step, wind, gusts, drag.
Wind (SPEC §8.4, ENU m/s) acts through the linear drag k_D (0.1 N s/m when wind is given without
``--drag``); gusts are :class:`~fishuav_dynamics.core.wind.WindModel`'s fleet field (seed ``--seed``).
A combination the vehicle refuses (``geometric`` without ``--mode full``) exits 2 naming the field.

``--compare DIR`` flies every valid (mode, controller) pair of SPEC §8.5 (reduced × {thesis, thesis_pi},
full × {thesis, thesis_pi, geometric}, default gains) through :data:`CASES` and writes
``DIR/controller_comparison.{png,md,csv}``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fishuav_dynamics import ConfigError, QuadrotorParams, Trajectory, simulate  # noqa: E402
from fishuav_dynamics.core.params import CONTROLLERS, MODES  # noqa: E402
from fishuav_dynamics.core.wind import WindModel, WindParams  # noqa: E402

STEP_VELOCITY = (0.4, 0.4, 0.4)  # m/s, world ENU (thesis §5.1.2)
SAMPLE_DT = 0.005  # s
AXES = ("x (east)", "y (north)", "z (up)")
WIND_DRAG = 0.1  # N s/m, k_D when wind is given without --drag (SPEC §8.4's example)
WIND_SEED = 7  # the default mission seed
WIND_HOLD = 0.2  # s, WindModel's hold interval (the swarm's Δt), so the air is the fleet's
GUST_TIME_CONSTANT = 2.0  # s, WindParams' default T

# SPEC §8.5: the pairs the vehicle accepts (geometric needs the rigid body)
COMPARE_PAIRS = (("reduced", "thesis"), ("reduced", "thesis_pi"),
                 ("full", "thesis"), ("full", "thesis_pi"), ("full", "geometric"))

log = logging.getLogger("fishuav.step_response")


@dataclasses.dataclass(frozen=True)
class Case:
    """One flight of the controller comparison: a constant ENU command from hover, optional wind."""

    name: str
    title: str
    v_cmd: tuple[float, float, float]  # m/s, ENU
    duration: float  # s
    wind_mean: tuple[float, float, float] | None = None  # m/s, ENU; None = still air
    gust_std: float = 0.0  # m/s
    drag: float = 0.0  # N s/m

    @property
    def is_step(self) -> bool:
        return self.wind_mean is None


CASES = (
    Case("step_0.4", "0.4 m/s step on every axis (Fig 5.2)", STEP_VELOCITY, 12.0),
    Case("step_2", "2 m/s horizontal step (east)", (2.0, 0.0, 0.0), 12.0),
    Case("wind_steady", "hover in a steady 5 m/s east wind, k_D = 0.1", (0.0, 0.0, 0.0), 60.0,
         (5.0, 0.0, 0.0), 0.0, WIND_DRAG),
    Case("wind_gust_hover", "hover, 5 m/s east wind + 1 m/s gusts, k_D = 0.1", (0.0, 0.0, 0.0), 60.0,
         (5.0, 0.0, 0.0), 1.0, WIND_DRAG),
    Case("wind_gust_cruise", "1 m/s cruise west (upwind), 5 m/s east wind + 1 m/s gusts, k_D = 0.1",
         (-1.0, 0.0, 0.0), 60.0, (5.0, 0.0, 0.0), 1.0, WIND_DRAG),
)


def wind_function(mean: Sequence[float], gust_std: float, duration: float, h: float, seed: int = WIND_SEED,
                  time_constant: float = GUST_TIME_CONSTANT) -> Sequence[float] | Callable[[float], np.ndarray]:
    """ENU wind for :func:`simulate`: the constant ``mean`` without gusts, else t -> the WindModel field.

    The field is WindModel's vehicle 0 (fleet gusts, SPEC §8.4) at every integrator step, hold interval
    i = step // n, step j = step % n (n = WIND_HOLD / h), precomputed over ``duration``.
    """
    if gust_std <= 0.0:
        return tuple(float(v) for v in mean)
    model = WindModel(WindParams(mean=tuple(mean), gust_std=gust_std, gust_time_constant=time_constant), seed,
                      integrator_step=h, hold_interval=WIND_HOLD)
    intervals = int(math.ceil(duration / WIND_HOLD)) + 1
    field = np.concatenate([model.interval(i, [0])[0] for i in range(intervals)])

    def wind(t: float) -> np.ndarray:
        return field[min(int(round(t / h)), len(field) - 1)]

    return wind


def run(mode: str = "reduced", duration: float = 12.0, params: QuadrotorParams | None = None,
        v_cmd: Sequence[float] = STEP_VELOCITY, wind=None) -> Trajectory:
    """Fly a step from hover (default the thesis §5.1 step: 0.4 m/s on all three axes)."""
    return simulate(params or QuadrotorParams(), v_cmd=tuple(v_cmd), duration=duration, mode=mode,
                    sample_dt=SAMPLE_DT, wind=wind)


def step_metrics(t: np.ndarray, y: np.ndarray, target: float) -> dict[str, float]:
    """Rise time (10–90 %), overshoot (%) and 2 % settling time of one step response from 0."""
    frac = y / target
    t10 = t[np.argmax(frac >= 0.1)] if np.any(frac >= 0.1) else np.nan
    t90 = t[np.argmax(frac >= 0.9)] if np.any(frac >= 0.9) else np.nan
    outside = np.nonzero(np.abs(frac - 1.0) > 0.02)[0]
    settle = np.nan if outside.size and outside[-1] == len(t) - 1 else (t[outside[-1] + 1] if outside.size else 0.0)
    return {"rise_time": float(t90 - t10), "overshoot_pct": float(max(0.0, frac.max() - 1.0) * 100.0),
            "settling_time": float(settle)}


def error_metrics(traj: Trajectory, v_cmd: Sequence[float]) -> dict[str, float]:
    """Velocity error e = v_cmd − v over the last half: steady error ‖mean e‖, mean ‖e‖ and RMS ‖e‖ (m/s)."""
    late = traj.t >= 0.5 * traj.t[-1]
    e = np.asarray(v_cmd, dtype=float) - traj.velocity[late]
    norms = np.linalg.norm(e, axis=1)
    return {"steady_error": float(np.linalg.norm(e.mean(axis=0))), "mean_abs_error": float(norms.mean()),
            "rms_error": float(np.sqrt(np.mean(norms ** 2)))}


def flight_metrics(traj: Trajectory) -> dict[str, float]:
    """Peak ‖Ω‖ (rad/s) and the fraction of samples in which a rotor was clipped."""
    return {"peak_body_rate": float(np.linalg.norm(traj.body_rates, axis=1).max()),
            "saturated_fraction": float(traj.saturated[1:].mean())}


def write_csv(traj: Trajectory, path: Path) -> None:
    """Every sample; units in the column names (world ENU, body FLU)."""
    header = (["t_s"] + [f"{q}_{a}_{u}" for q, u in (("position", "m"), ("velocity", "mps")) for a in "xyz"]
              + ["roll_rad", "pitch_rad", "yaw_rad"] + [f"rate_{a}_radps" for a in "xyz"]
              + [f"rotor_speed_{i}_radps" for i in range(1, 5)] + ["saturated"])
    columns = np.column_stack([traj.t, traj.position, traj.velocity, traj.euler, traj.body_rates,
                               traj.rotor_speeds]) + 0.0  # + 0.0 turns -0.0 into 0.0
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row, saturated in zip(columns, traj.saturated, strict=True):
            writer.writerow([f"{v:.9g}" for v in row] + [int(saturated)])


def _step_text(step: Sequence[float]) -> str:
    if len(set(step)) == 1:
        return f"{step[0]:g} m/s"
    return "(" + ", ".join(f"{v:g}" for v in step) + ") m/s"


def plot_angular_rates(traj: Trajectory, mode: str, path: Path, step: Sequence[float] = STEP_VELOCITY,
                       setting: str = "") -> None:
    """Fig 5.1: body angular rates (FLU) versus time."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    labels = ("roll rate p (about forward x)", "pitch rate q (about left y)", "yaw rate r (about up z)")
    for i, label in enumerate(labels):
        ax.plot(traj.t, traj.body_rates[:, i], label=label, linewidth=1.4)
    what = "on all axes" if len(set(step)) == 1 else "(x, y, z)"
    ax.set_title(f"Fig 5.1 — angular rates, step to {_step_text(step)} {what} ({mode} model{setting})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("body angular rate, FLU [rad/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right")
    inset = ax.inset_axes((0.45, 0.12, 0.35, 0.35))
    early = traj.t <= 1.0
    for i in range(3):
        inset.plot(traj.t[early], traj.body_rates[early, i], linewidth=1.0)
    inset.set_title("first second", fontsize=8)
    inset.tick_params(labelsize=7)
    inset.grid(True, alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_velocity_control(traj: Trajectory, mode: str, path: Path, step: Sequence[float] = STEP_VELOCITY,
                          setting: str = "") -> None:
    """Fig 5.2: velocity components versus time, with the command."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for i, axis in enumerate(AXES):
        ax.plot(traj.t, traj.velocity[:, i], label=f"v_{axis}", linewidth=1.6)
    if len(set(step)) == 1:
        ax.axhline(step[0], color="black", linestyle="--", linewidth=1.0, label=f"command {step[0]:g} m/s")
    else:
        for i, axis in enumerate(AXES):
            ax.axhline(step[i], color=f"C{i}", linestyle="--", linewidth=1.0, label=f"command {axis}")
    ax.set_title(f"Fig 5.2 — velocity control from hover to {_step_text(step)}, world ENU ({mode} model{setting})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("velocity [m/s]")
    lo, hi = min(0.0, *step), max(0.0, *step)
    span = (hi - lo) or 1.0
    ax.set_ylim(lo - 0.25 * span, hi + 0.5 * span)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_tag(mode: str, controller: str = "thesis", step: Sequence[float] = STEP_VELOCITY,
            wind: Sequence[float] | None = None, gust_std: float = 0.0, drag: float = 0.0,
            seed: int = WIND_SEED) -> str:
    """File-name tag: the mode, then whatever differs from the thesis case (controller, step, wind, drag)."""
    parts = [mode]
    if controller != "thesis":
        parts.append(controller)
    if tuple(step) != STEP_VELOCITY:
        parts.append("step" + "_".join(f"{v:g}" for v in step))
    if wind is not None:
        parts.append("wind" + "_".join(f"{v:g}" for v in wind))
        if gust_std > 0.0:
            parts.append(f"gust{gust_std:g}" + (f"_seed{seed}" if seed != WIND_SEED else ""))
    if drag != (WIND_DRAG if wind is not None else 0.0):
        parts.append(f"drag{drag:g}")
    return "_".join(parts)


def _vector(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z (m/s, ENU), got {text!r}")
    return values  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------- comparison


def fly_case(case: Case, mode: str, controller: str, params: QuadrotorParams | None = None,
             seed: int = WIND_SEED) -> Trajectory:
    """Fly one comparison case with (mode, controller) on ``params`` (default gains)."""
    base = params or QuadrotorParams()
    params = dataclasses.replace(base, mode=mode, controller=controller, linear_drag=case.drag)
    wind = (None if case.wind_mean is None else
            wind_function(case.wind_mean, case.gust_std, case.duration, params.integrator_step, seed))
    return run(mode, case.duration, params, case.v_cmd, wind)


def case_metrics(case: Case, traj: Trajectory) -> dict[str, object]:
    """Per-axis step metrics (commanded axes) for a step case, error metrics for a wind case; plus
    peak ‖Ω‖ and the saturated fraction."""
    out: dict[str, object] = dict(flight_metrics(traj))
    if case.is_step:
        out["axes"] = {"xyz"[i]: step_metrics(traj.t, traj.velocity[:, i], case.v_cmd[i])
                       for i in range(3) if case.v_cmd[i] != 0.0}
    else:
        out.update(error_metrics(traj, case.v_cmd))
    return out


def compare(params: QuadrotorParams | None = None, cases: Sequence[Case] = CASES,
            pairs: Sequence[tuple[str, str]] = COMPARE_PAIRS, seed: int = WIND_SEED):
    """Fly every case with every pair: {(case name, mode, controller): (trajectory, metrics)}."""
    results = {}
    for case in cases:
        for mode, controller in pairs:
            traj = fly_case(case, mode, controller, params, seed)
            results[(case.name, mode, controller)] = (traj, case_metrics(case, traj))
    return results


CSV_FIELDS = ("case", "mode", "controller", "axis", "rise_time_s", "overshoot_pct", "settling_time_s",
              "steady_error_mps", "mean_abs_error_mps", "rms_error_mps", "peak_body_rate_radps",
              "saturated_fraction")


def _fmt(value: float, digits: int) -> str:
    return "—" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def write_comparison_csv(results, cases: Sequence[Case], path: Path) -> None:
    """One row per (case, mode, controller, commanded axis) for the steps, per (case, mode, controller) in wind."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_FIELDS)
        for case in cases:
            for (name, mode, controller), (_, m) in results.items():
                if name != case.name:
                    continue
                tail = [f"{m['peak_body_rate']:.6g}", f"{m['saturated_fraction']:.6g}"]
                if case.is_step:
                    for axis, s in m["axes"].items():
                        writer.writerow([name, mode, controller, axis, f"{s['rise_time']:.6g}",
                                         f"{s['overshoot_pct']:.6g}", f"{s['settling_time']:.6g}", "", "", ""]
                                        + tail)
                else:
                    writer.writerow([name, mode, controller, "xyz", "", "", "", f"{m['steady_error']:.6g}",
                                     f"{m['mean_abs_error']:.6g}", f"{m['rms_error']:.6g}"] + tail)


def comparison_markdown(results, cases: Sequence[Case], params: QuadrotorParams) -> str:
    """The markdown report: conditions, then one table per case."""
    ki = ", ".join(f"{v:g}" for v in params.velocity_integral_gain)
    wind_speed, k = 5.0, params.velocity_gain[0]
    p_only = WIND_DRAG * wind_speed / (params.mass * k + WIND_DRAG)
    p_only_spec = WIND_DRAG * wind_speed / (params.mass * k)
    lines = [
        "# Velocity controllers compared (SPEC §8.5)",
        "",
        "Generated by `python -m fishuav_dynamics.step_response --compare docs/figures/controllers`. Single vehicle",
        f"from hover, RK4 h = {params.integrator_step:g} s, controllers every h, samples every {SAMPLE_DT:g} s.",
        f"Gains (defaults): K = {params.velocity_gain[0]:g} 1/s, attitude PID ({params.pid_kp:g}, {params.pid_ki:g}, "
        f"{params.pid_kd:g}); thesis_pi and geometric K_i = ({ki}) 1/s²; geometric ω_n = "
        f"{params.attitude_bandwidth:g} rad/s, ζ = {params.attitude_damping:g} (k_R = ω_n² J, k_Ω = 2ζω_n J).",
        f"Wind cases: k_D = {WIND_DRAG:g} N s/m; gusts are WindModel's fleet field (Gauss–Markov, T = "
        f"{GUST_TIME_CONSTANT:g} s, seed {WIND_SEED}), the same air for every controller.",
        "",
        "Step metrics per commanded axis (x / y / z for the 0.4 m/s step): rise time 10–90 %, overshoot, 2 % "
        "settling time.",
        "Wind metrics over the last half of the flight, e = v_cmd − v: steady error ‖mean e‖, mean ‖e‖, RMS ‖e‖.",
        "Peak ‖Ω‖: largest body-rate magnitude; saturated: share of 5 ms samples in which a rotor was clipped.",
        "",
        f"The P loop's (thesis) steady drift in a steady wind |w| is k_D|w|/(mK + k_D) = {p_only:.4f} m/s here "
        f"(SPEC §8.4's k_D|w|/(mK) = {p_only_spec:.2f} m/s neglects the drag on the drift itself).",
    ]
    for case in cases:
        rows = [(mode, controller, m) for (name, mode, controller), (_, m) in results.items() if name == case.name]
        lines += ["", f"## {case.title}", ""]
        if case.is_step:
            lines += ["| mode | controller | rise [s] | overshoot [%] | settling [s] | peak ‖Ω‖ [rad/s] "
                      "| saturated [%] |", "|---|---|---|---|---|---|---|"]
            for mode, controller, m in rows:
                axes = m["axes"].values()
                cells = [" / ".join(_fmt(s[key], digits) for s in axes)
                         for key, digits in (("rise_time", 2), ("overshoot_pct", 1), ("settling_time", 2))]
                lines.append(f"| {mode} | {controller} | " + " | ".join(cells)
                             + f" | {m['peak_body_rate']:.2f} | {100 * m['saturated_fraction']:.1f} |")
        else:
            lines += ["| mode | controller | steady error [m/s] | mean ‖e‖ [m/s] | RMS ‖e‖ [m/s] | peak ‖Ω‖ [rad/s] "
                      "| saturated [%] |", "|---|---|---|---|---|---|---|"]
            for mode, controller, m in rows:
                lines.append(f"| {mode} | {controller} | {m['steady_error']:.4f} | {m['mean_abs_error']:.4f} | "
                             f"{m['rms_error']:.4f} | {m['peak_body_rate']:.2f} | "
                             f"{100 * m['saturated_fraction']:.1f} |")
    return "\n".join(lines) + "\n"


def plot_comparison(results, cases: Sequence[Case], path: Path) -> None:
    """The 2 m/s step and the wind cases: east velocity versus time, one line per (mode, controller)."""
    shown = [c for c in cases if c.name != "step_0.4"]
    ncols = 2
    nrows = int(math.ceil(len(shown) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(12, 4.2 * nrows), layout="constrained", squeeze=False)
    colors = {name: f"C{i}" for i, name in enumerate(CONTROLLERS)}
    styles = {"reduced": "--", "full": "-", "thesis_full": ":"}
    for ax, case in zip(axes.flat, shown, strict=False):
        window = 6.0 if case.is_step else case.duration
        for (name, mode, controller), (traj, _) in results.items():
            if name != case.name:
                continue
            keep = traj.t <= window
            ax.plot(traj.t[keep], traj.velocity[keep, 0], color=colors[controller], linestyle=styles[mode],
                    linewidth=1.3, label=f"{controller} ({mode})")
        ax.axhline(case.v_cmd[0], color="black", linestyle=":", linewidth=1.0, label="command")
        ax.set_title(case.title, fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("east velocity v_x [m/s]")
        ax.grid(True, alpha=0.3)
        if case.is_step:
            ax.set_ylim(-0.1, 1.3 * case.v_cmd[0])
    for ax in list(axes.flat)[len(shown):]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Velocity controllers (SPEC §8.5): dashed = reduced model, solid = full rigid body")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_compare(out: Path, params: QuadrotorParams | None = None) -> list[Path]:
    """``--compare``: fly, then write controller_comparison.{png,md,csv} into ``out``."""
    params = params or QuadrotorParams()
    out.mkdir(parents=True, exist_ok=True)
    results = compare(params)
    paths = [out / "controller_comparison.png", out / "controller_comparison.md", out / "controller_comparison.csv"]
    plot_comparison(results, CASES, paths[0])
    paths[1].write_text(comparison_markdown(results, CASES, params))
    write_comparison_csv(results, CASES, paths[2])
    return paths


# ---------------------------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="output directory (created) of one flight")
    parser.add_argument("--compare", type=Path, metavar="OUT_DIR",
                        help="fly every valid (mode, controller) pair through the comparison cases and write "
                             "controller_comparison.{png,md,csv} into OUT_DIR")
    parser.add_argument("--mode", choices=MODES, default="reduced", help="vehicle model (SPEC §1)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="thesis",
                        help="velocity controller (SPEC §8.5); geometric needs --mode full")
    parser.add_argument("--step", type=_vector, default=STEP_VELOCITY, metavar="VX,VY,VZ",
                        help="commanded ENU velocity [m/s] (default the thesis 0.4,0.4,0.4)")
    parser.add_argument("--wind", type=_vector, metavar="WX,WY,WZ", help="mean wind, ENU [m/s] (SPEC §8.4)")
    parser.add_argument("--gust-std", type=float, default=0.0, help="sigma of the Gauss-Markov gusts [m/s]")
    parser.add_argument("--drag", type=float, help=f"linear drag k_D [N s/m] (default {WIND_DRAG:g} with wind, "
                                                   "else 0 = thesis)")
    parser.add_argument("--seed", type=int, default=WIND_SEED, help="seed of the gusts' stream")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time [s]")
    args = parser.parse_args(argv)
    if (args.out is None) == (args.compare is None):
        parser.error("give exactly one of --out DIR or --compare OUT_DIR")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.compare is not None:
        for path in run_compare(args.compare):
            log.info("wrote %s", path)
        return 0
    wind_mean = args.wind if args.wind is not None or args.gust_std <= 0.0 else (0.0, 0.0, 0.0)
    drag = args.drag if args.drag is not None else (WIND_DRAG if wind_mean is not None else 0.0)
    try:
        # from_mapping validates ranges (k_D, sigma) as a config file would, with the field's name
        params = QuadrotorParams.from_mapping({"mode": args.mode, "controller": args.controller,
                                               "linear_drag": drag})
        if wind_mean is not None:
            WindParams.from_mapping({"mean": list(wind_mean), "gust_std": args.gust_std})
    except ConfigError as exc:
        hint = " (use --mode full)" if exc.field == "vehicle.controller" else ""
        print(f"step_response: {exc}{hint}", file=sys.stderr)
        return 2
    wind = (None if wind_mean is None else
            wind_function(wind_mean, args.gust_std, args.duration, params.integrator_step, args.seed))
    step = tuple(args.step)
    tag = run_tag(args.mode, args.controller, step, wind_mean, args.gust_std, drag, args.seed)
    setting = tag[len(args.mode):].replace("_", " ").strip()
    setting = f", {setting}" if setting else ""
    args.out.mkdir(parents=True, exist_ok=True)
    traj = run(args.mode, args.duration, params, step, wind)
    paths = (args.out / f"fig5_1_angular_rates_{tag}.png",
             args.out / f"fig5_2_velocity_control_{tag}.png",
             args.out / f"step_response_{tag}.csv")
    plot_angular_rates(traj, args.mode, paths[0], step, setting)
    plot_velocity_control(traj, args.mode, paths[1], step, setting)
    write_csv(traj, paths[2])
    for i, axis in enumerate(AXES):
        if step[i] == 0.0:
            continue
        m = step_metrics(traj.t, traj.velocity[:, i], step[i])
        log.info("v_%-10s rise %.2f s, overshoot %.1f %%, 2%% settling %.2f s, final %.4f m/s", axis,
                 m["rise_time"], m["overshoot_pct"], m["settling_time"], traj.velocity[-1, i])
    if wind_mean is not None:
        e = error_metrics(traj, step)
        log.info("velocity error over the last half: steady |mean e| %.4f m/s, mean |e| %.4f m/s, RMS %.4f m/s",
                 e["steady_error"], e["mean_abs_error"], e["rms_error"])
    log.info("peak |body rate| %.3f rad/s; rotors saturated on %d of %d samples",
             float(np.abs(traj.body_rates).max()), int(traj.saturated.sum()), len(traj.t))
    for path in paths:
        log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
