"""Single-vehicle step response, thesis §5.1: Fig 5.1 (angular rates) and Fig 5.2 (velocity control).

From hover, the vehicle is commanded ẋ_d = ẏ_d = ż_d = 0.4 m/s (world ENU) and flown with
:func:`fishuav_dynamics.simulate` (RK4, h = 1 ms, controllers every h; SPEC §1–§2).

    python -m fishuav_dynamics.step_response --out DIR [--mode reduced|full] [--duration 12]

writes ``DIR/fig5_1_angular_rates_<mode>.png``, ``DIR/fig5_2_velocity_control_<mode>.png`` and
``DIR/step_response_<mode>.csv`` (every sample: position, velocity, Euler angles, body rates,
rotor speeds, saturation flag) and logs rise time, overshoot and settling time per axis.
"""

from __future__ import annotations

import argparse
import csv
import logging
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fishuav_dynamics import QuadrotorParams, Trajectory, simulate  # noqa: E402
from fishuav_dynamics.core.params import MODES  # noqa: E402

STEP_VELOCITY = (0.4, 0.4, 0.4)  # m/s, world ENU (thesis §5.1.2)
SAMPLE_DT = 0.005  # s
AXES = ("x (east)", "y (north)", "z (up)")

log = logging.getLogger("fishuav.step_response")


def run(mode: str = "reduced", duration: float = 12.0,
        params: QuadrotorParams | None = None) -> Trajectory:
    """Fly the thesis §5.1 step: hover, then 0.4 m/s on all three axes."""
    return simulate(params or QuadrotorParams(), v_cmd=STEP_VELOCITY, duration=duration, mode=mode,
                    sample_dt=SAMPLE_DT)


def step_metrics(t: np.ndarray, y: np.ndarray, target: float) -> dict[str, float]:
    """Rise time (10–90 %), overshoot (%) and 2 % settling time of one step response from 0."""
    frac = y / target
    t10 = t[np.argmax(frac >= 0.1)] if np.any(frac >= 0.1) else np.nan
    t90 = t[np.argmax(frac >= 0.9)] if np.any(frac >= 0.9) else np.nan
    outside = np.nonzero(np.abs(frac - 1.0) > 0.02)[0]
    settle = np.nan if outside.size and outside[-1] == len(t) - 1 else (t[outside[-1] + 1] if outside.size else 0.0)
    return {"rise_time": float(t90 - t10), "overshoot_pct": float(max(0.0, frac.max() - 1.0) * 100.0),
            "settling_time": float(settle)}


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


def plot_angular_rates(traj: Trajectory, mode: str, path: Path) -> None:
    """Fig 5.1: body angular rates (FLU) versus time."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    labels = ("roll rate p (about forward x)", "pitch rate q (about left y)", "yaw rate r (about up z)")
    for i, label in enumerate(labels):
        ax.plot(traj.t, traj.body_rates[:, i], label=label, linewidth=1.4)
    ax.set_title(f"Fig 5.1 — angular rates, step to 0.4 m/s on all axes ({mode} model)")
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


def plot_velocity_control(traj: Trajectory, mode: str, path: Path) -> None:
    """Fig 5.2: velocity components versus time, with the commanded 0.4 m/s."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for i, axis in enumerate(AXES):
        ax.plot(traj.t, traj.velocity[:, i], label=f"v_{axis}", linewidth=1.6)
    ax.axhline(STEP_VELOCITY[0], color="black", linestyle="--", linewidth=1.0, label="command 0.4 m/s")
    ax.set_title(f"Fig 5.2 — velocity control from hover to 0.4 m/s, world ENU ({mode} model)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("velocity [m/s]")
    ax.set_ylim(-0.1, 0.6)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory (created)")
    parser.add_argument("--mode", choices=MODES, default="reduced", help="vehicle model (SPEC §1)")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time [s]")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    traj = run(args.mode, args.duration)
    paths = (args.out / f"fig5_1_angular_rates_{args.mode}.png",
             args.out / f"fig5_2_velocity_control_{args.mode}.png",
             args.out / f"step_response_{args.mode}.csv")
    plot_angular_rates(traj, args.mode, paths[0])
    plot_velocity_control(traj, args.mode, paths[1])
    write_csv(traj, paths[2])
    for i, axis in enumerate(AXES):
        m = step_metrics(traj.t, traj.velocity[:, i], STEP_VELOCITY[i])
        log.info("v_%-10s rise %.2f s, overshoot %.1f %%, 2%% settling %.2f s, final %.4f m/s", axis,
                 m["rise_time"], m["overshoot_pct"], m["settling_time"], traj.velocity[-1, i])
    log.info("peak |body rate| %.3f rad/s; rotors saturated on %d of %d samples",
             float(np.abs(traj.body_rates).max()), int(traj.saturated.sum()), len(traj.t))
    for path in paths:
        log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
