"""Steady-state target MSD of the ``position`` and ``constant_velocity`` estimators on a moving target (SPEC §8.1).

``.venv/bin/python scripts/target_estimator_study.py [--seeds 1 2 3] [--sigma 0.5] [--kappas 0.02 0.05 ...]``

Estimation only (no flight): N agents on a ring graph (each node linked to k − 1 and k + 1, uniform weights
1/3, which on a ring are also the Metropolis weights), each measuring s = w⁰(t_i) + N(0, σ² I) every
Δt = 0.2 s, μ = 0.5. Every estimator sees the same noise (common random numbers). Per target, estimator and
seed: the MSD mean_k ‖w_k − w⁰(t_i)‖² and the tracking lag averaged over steps after ``--settle`` seconds,
then averaged over seeds; for the constant-velocity filter also the velocity MSD ‖u^f − u⁰‖², the noise the
pursuit feed-forward passes into the command. Prints markdown tables.
"""

from __future__ import annotations

import argparse

import numpy as np

from fishuav_swarm.core import atc, metrics
from fishuav_swarm.core import target as tg

DT = 0.2
MU = 0.5
CENTRE = (50.0, 50.0, 50.0)


def targets() -> dict[str, tg.TargetMotionParams]:
    """The target motions of the study (the brief's four, then references and manoeuvring ones)."""
    return {
        "circle r=20 v=0.8": tg.TargetMotionParams(kind="circle", radius=20.0, speed=0.8),
        "circle r=20 v=1.5": tg.TargetMotionParams(kind="circle", radius=20.0, speed=1.5),
        "linear v=0.8": tg.TargetMotionParams(kind="linear", velocity=(0.8, 0.0, 0.0)),
        "linear v=1.5": tg.TargetMotionParams(kind="linear", velocity=(1.5, 0.0, 0.0)),
        "static": tg.TargetMotionParams(),
        "linear v=0.4": tg.TargetMotionParams(kind="linear", velocity=(0.4, 0.0, 0.0)),
        "figure8 a=20 w=0.04 (default)": tg.TargetMotionParams(kind="figure8"),
        "waypoints square v=1 (default)": tg.TargetMotionParams(kind="waypoints"),
        "random_walk (default)": tg.TargetMotionParams(kind="random_walk"),
    }


def ring(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbour rows (n, 2), mask (n, 2) and weights (n, 3) = 1/3 of the ring graph."""
    k = np.arange(n)
    rows = np.stack([(k - 1) % n, (k + 1) % n], axis=1)
    return rows, np.ones((n, 2), dtype=bool), np.full((n, 3), 1.0 / 3.0)


def run(params: tg.TargetMotionParams, seed: int, kappas: list[float], n: int, sigma: float, steps: int,
        settle_steps: int) -> dict[str, dict[str, float]]:
    """One run of every estimator on the same noise; {estimator: {msd, lag, velocity_msd}} after settling."""
    motion = tg.TargetMotion(params, CENTRE, seed, DT)
    noise = np.random.default_rng([seed, 8_1]).standard_normal((steps, n, 3)) * sigma
    rows, mask, a = ring(n)
    names = ["position"] + [f"cv k={k:.3f}" for k in kappas]
    gains = [None] + list(kappas)
    state = {}  # (name, cooperative) -> (w, u)
    sums = {(name, coop): np.zeros(3) for name in names for coop in (True, False)}
    for i in range(steps):
        truth, truth_u = motion.state(i)
        s = truth + noise[i]
        for name, kappa in zip(names, gains, strict=True):
            for coop in (True, False):
                key = (name, coop)
                if i == 0:
                    state[key] = tg.cv_initial(s)
                else:
                    w, u = state[key]
                    if kappa is None:  # the thesis's estimator, SPEC §3.2
                        psi_f, psi_u = atc.adapt_step(w, s, MU), u
                    else:
                        psi_f, psi_u = tg.cv_adapt(tg.cv_predict(w, u, DT), u, s, MU, kappa, DT)
                    state[key] = (tg.cv_combine(psi_f, psi_u, psi_f[rows], psi_u[rows], a, mask) if coop
                                  else (psi_f, psi_u))
                if i >= settle_steps:
                    w, u = state[key]
                    sums[key] += (metrics.mean_square_deviation(w, truth), tg.tracking_lag(w, truth, truth_u),
                                  tg.velocity_msd(u, truth_u))
    count = steps - settle_steps
    return {f"{name} {'diffusion' if coop else 'non-coop'}": dict(zip(("msd", "lag", "velocity_msd"),
                                                                     sums[(name, coop)] / count, strict=True))
            for name in names for coop in (True, False)}


def gain_table(kappas: list[float]) -> None:
    """Per κ: the α–β filter's slowest pole, analytic noise gains and a noise-free settling time."""
    print("\n### gains (mu = 0.5, one filter; settle = noise-free linear 1.5 m/s from u = 0 until the error "
          "stays < 5 cm)\n")
    print("| kappa | max abs pole | var(w)/sigma^2 | var(u)/sigma^2, 1/s^2 | settle s |")
    print("|---|---|---|---|---|")
    for kappa in [0.0, *kappas]:
        poles = np.abs(np.roots([1.0, -(2.0 - MU - kappa), 1.0 - MU]))
        w, u = np.zeros((1, 3)), np.zeros((1, 3))
        last = 0
        for i in range(1, 3000):
            s = np.array([[1.5 * i * DT, 0.0, 0.0]])
            w, u = tg.cv_noncooperative_step(w, u, s, MU, kappa, DT)
            if abs(s[0, 0] - w[0, 0]) > 0.05:
                last = i
        position_gain, velocity_gain = tg.cv_noise_gains(MU, kappa, DT)
        settle = "never (lag 0.30 m)" if kappa == 0.0 else f"{(last + 1) * DT:.1f}"
        print(f"| {kappa:.4f} | {poles.max():.4f} | {position_gain:.4f} | {velocity_gain:.4f} | {settle} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--n", type=int, default=27, help="agents on the ring")
    parser.add_argument("--sigma", type=float, default=0.5, help="measurement noise per axis, m")
    parser.add_argument("--kappas", type=float, nargs="+",
                        default=[0.02, 0.05, tg.critical_kappa(MU), 0.1, tg.benedict_bordner_kappa(MU), 0.3])
    parser.add_argument("--time", type=float, default=300.0, help="s per run")
    parser.add_argument("--settle", type=float, default=30.0, help="s left out before averaging")
    parser.add_argument("--only", nargs="*", help="substrings of the target names to run")
    args = parser.parse_args()
    steps, settle = int(round(args.time / DT)), int(round(args.settle / DT))
    print(f"N = {args.n} ring (weights 1/3), sigma = {args.sigma} m per axis, dt = {DT} s, mu = {MU}, "
          f"seeds {args.seeds}, averaged over t in [{args.settle}, {args.time}) s; "
          f"Benedict-Bordner kappa = {tg.benedict_bordner_kappa(MU):.4f}, critical kappa = {tg.critical_kappa(MU):.4f}")
    gain_table(args.kappas)
    summary = []
    for label, params in targets().items():
        if args.only and not any(key in label for key in args.only):
            continue
        results = [run(params, seed, args.kappas, args.n, args.sigma, steps, settle) for seed in args.seeds]
        print(f"\n### {label}\n")
        print("| estimator | MSD m^2 (mean over seeds) | per seed | lag m | velocity MSD (m/s)^2 |")
        print("|---|---|---|---|---|")
        for name in results[0]:
            msd = [r[name]["msd"] for r in results]
            lag = np.mean([r[name]["lag"] for r in results])
            vel = np.mean([r[name]["velocity_msd"] for r in results])
            per_seed = ", ".join(f"{m:.4f}" for m in msd)
            print(f"| {name} | {np.mean(msd):.4f} | {per_seed} | {lag:+.3f} | "
                  f"{'-' if name.startswith('position') else f'{vel:.4f}'} |")
        summary.append((label, {name: np.mean([r[name]["msd"] for r in results]) for name in results[0]}))
    names = list(summary[0][1]) if summary else []
    print("\n### summary: steady-state MSD m^2, mean over seeds\n")
    print("| target | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for label, row in summary:
        print(f"| {label} | " + " | ".join(f"{row[name]:.4f}" for name in names) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
