"""Vehicle throughput: simulated vehicle-seconds per wall-second, ours versus RotorPy, same run.

Ours: the closed-loop cascade of SPEC §2 at reference accuracy (RK4, h = 1 ms, controllers every h),
held 0.2 s at a time, per plant mode (reduced, full, thesis_full) and velocity controller (thesis and
thesis_pi for every mode, geometric for full): one vehicle through the serial kernel, and 27 through
``VehicleBatch.hold``, which spreads a fleet over the cores; then 27 through the serial fleet kernel
(``kernels.hold_fleet``, scalars in registers) and through its per-vehicle oracle (``kernels.advance_hold_batch``,
the kernel before issue 16), so the same run shows the fleet kernel's speed-up. Each row is measured in
interleaved rounds and the best round is reported, with wall- and CPU-time throughput, because the machine may be shared
(CPU time shows what the thread pool costs). Then each mode's cost relative to reduced (time per
vehicle-second, same controller and N) and each row's throughput relative to RotorPy.

RotorPy (``pip install rotorpy==3.0.0``, a bench-only extra): ``Multirotor`` (Crazyflie parameters,
aerodynamics and motor lag on, scipy ``solve_ivp`` RK45 per step) with ``SE3Control`` at 100 Hz,
tracking the same velocity commands (flat output x_dot = command, x = its integral). If RotorPy cannot be imported the
reason is printed and only our numbers are reported.

    .venv/bin/python bench/vehicle.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from fishuav_dynamics import QuadrotorParams, VehicleBatch
from fishuav_dynamics.core import frames, kernels

HOLD = 0.2  # s, network step Δt (SPEC §1)
ROTORPY_RATE = 100.0  # Hz
N_COMMANDS = 16
# a task both vehicles fly well: RotorPy's Crazyflie loses track of 2 m/s steps every 0.2 s
COMMAND_SPEED = 1.0  # m/s
COMMAND_PERIOD = 1.0  # s


def command_sequence(n_vehicles: int, seed: int = 3) -> np.ndarray:
    """(N_COMMANDS, n, 3) world ENU velocity commands, |v| <= COMMAND_SPEED, each flown COMMAND_PERIOD."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-COMMAND_SPEED, COMMAND_SPEED, (N_COMMANDS, n_vehicles, 3))
    return v / np.maximum(1.0, np.linalg.norm(v, axis=-1, keepdims=True) / COMMAND_SPEED)


def command_at(commands: np.ndarray, t: float) -> np.ndarray:
    return commands[int(t / COMMAND_PERIOD + 1e-9) % N_COMMANDS]


class Meter:
    """Wall and process-CPU time of a loop; CPU time is less disturbed by other load on the machine."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def running(self) -> bool:
        return time.perf_counter() - self.wall0 < self.seconds

    def result(self, vehicle_seconds: float, **extra: float) -> dict[str, float]:
        wall, cpu = time.perf_counter() - self.wall0, time.process_time() - self.cpu0
        return {"vehicle_s": vehicle_seconds, "wall_s": wall, "cpu_s": cpu,
                "per_wall_s": vehicle_seconds / wall, "per_cpu_s": vehicle_seconds / cpu, **extra}


KERNELS = {"fleet": kernels.hold_fleet, "oracle": kernels.advance_hold_batch}


def bench_ours(n_vehicles: int, seconds: float, mode: str = "reduced", controller: str = "thesis",
               serial: str | None = None) -> dict[str, float]:
    """``VehicleBatch.hold`` (a fleet is spread over the cores), or with ``serial`` ("fleet": kernels.hold_fleet,
    "oracle": its per-vehicle oracle kernels.advance_hold_batch) that kernel on one core."""
    params = QuadrotorParams(mode=mode, controller=controller)
    positions = np.column_stack([np.arange(n_vehicles) * 6.0, np.zeros(n_vehicles), np.full(n_vehicles, 10.0)])
    batch = VehicleBatch.hover(params, positions)
    commands = command_sequence(n_vehicles)
    if serial:
        p, mode_index, n_steps = params.as_array(), params.mode_index, batch.steps_for(HOLD)
        still_air = np.zeros((n_vehicles, 0, 3))

        kernel = KERNELS[serial]

        def hold(v_world: np.ndarray) -> None:  # VehicleBatch.hold without the thread pool
            kernel(batch.plant, batch.control, batch.rotor_speeds, np.ascontiguousarray(frames.enu_to_ned(v_world)),
                   still_air, n_steps, mode_index, p, batch.saturated_steps)
    else:
        def hold(v_world: np.ndarray) -> None:
            batch.hold(v_world, HOLD)
    t0 = time.perf_counter()
    hold(commands[0])  # compiles (or loads the numba cache) on first use
    warmup = time.perf_counter() - t0
    holds = 0
    meter = Meter(seconds)
    while meter.running():
        hold(command_at(commands, holds * HOLD))
        holds += 1
    assert np.all(np.isfinite(batch.plant)), "vehicle state diverged"
    return meter.result(n_vehicles * holds * HOLD, warmup_s=warmup)


def bench_rotorpy(seconds: float) -> dict[str, float]:
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    vehicle = Multirotor(quad_params)
    controller = SE3Control(quad_params)
    state = {key: np.array(value, dtype=float) for key, value in vehicle.initial_state.items()}
    commands = command_sequence(1)[:, 0, :]
    dt = 1.0 / ROTORPY_RATE
    x_ref = state["x"].copy()
    steps = 0
    meter = Meter(seconds)
    while meter.running():
        v_cmd = command_at(commands, steps * dt)
        flat = {"x": x_ref, "x_dot": v_cmd, "x_ddot": np.zeros(3), "x_dddot": np.zeros(3),
                "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0}
        control = controller.update(steps * dt, state, flat)
        state = vehicle.step(state, control, dt)
        x_ref = x_ref + v_cmd * dt
        steps += 1
    assert np.all(np.isfinite(state["x"])), "RotorPy state diverged"
    return meter.result(steps * dt, warmup_s=0.0, tracking_error_m=float(np.linalg.norm(state["x"] - x_ref)))


def best_of(rounds: list[dict[str, float]]) -> dict[str, float]:
    """The least disturbed round (highest throughput per wall-second)."""
    return max(rounds, key=lambda r: r["per_wall_s"])


MODES_CONTROLLERS = [("reduced", "thesis"), ("reduced", "thesis_pi"), ("full", "thesis"), ("full", "thesis_pi"),
                     ("full", "geometric"), ("thesis_full", "thesis"), ("thesis_full", "thesis_pi")]
FLEET = 27
ROTORPY = "RotorPy Multirotor+SE3Control, 100 Hz"
FLEET_SERIAL = "fishuav, hold_fleet, serial"
ORACLE_SERIAL = "fishuav, advance_hold_batch, serial"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per row, split over rounds [s]")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the best is reported")
    args = parser.parse_args()
    per_round = args.seconds / args.rounds
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}; {args.rounds} interleaved rounds of {per_round:.2f} s per row")
    # (simulator, mode, controller, N, run)
    cases: list[tuple[str, str, str, int, Callable[[], dict[str, float]]]] = []
    for mode, controller in MODES_CONTROLLERS:
        cases.append(("fishuav, RK4 1 ms, ctrl 1 kHz, serial", mode, controller, 1,
                      lambda m=mode, c=controller: bench_ours(1, per_round, m, c, serial="fleet")))
        cases.append(("fishuav, VehicleBatch.hold", mode, controller, FLEET,
                      lambda m=mode, c=controller: bench_ours(FLEET, per_round, m, c)))
        for name, kernel in ((FLEET_SERIAL, "fleet"), (ORACLE_SERIAL, "oracle")):
            cases.append((name, mode, controller, FLEET,
                          lambda m=mode, c=controller, k=kernel: bench_ours(FLEET, per_round, m, c, serial=k)))
    try:
        import rotorpy  # noqa: F401

        cases.append((ROTORPY, "-", "SE3Control", 1, lambda: bench_rotorpy(per_round)))
    except Exception as exc:  # noqa: BLE001 - any import failure of the optional extra
        print(f"RotorPy not measured: {type(exc).__name__}: {exc}")
    rounds: list[list[dict[str, float]]] = [[] for _ in cases]
    for _ in range(args.rounds):
        for i, case in enumerate(cases):
            try:
                rounds[i].append(case[-1]())
            except Exception as exc:  # noqa: BLE001 - report and go on with the other rows
                print(f"{case[0]} {case[1]}/{case[2]} N={case[3]} failed: {type(exc).__name__}: {exc}")
    rows = [(name, mode, ctrl, n, best_of(r)) for (name, mode, ctrl, n, _), r in zip(cases, rounds, strict=True) if r]
    print()
    print(f"{'simulator':<38} {'mode':<12} {'controller':<10} {'N':>3} {'veh-s':>8} {'wall s':>7} "
          f"{'veh-s/wall-s':>13} {'veh-s/CPU-s':>12}")
    for name, mode, ctrl, n, r in rows:
        print(f"{name:<38} {mode:<12} {ctrl:<10} {n:>3} {r['vehicle_s']:>8.1f} {r['wall_s']:>7.2f} "
              f"{r['per_wall_s']:>13.1f} {r['per_cpu_s']:>12.1f}")
    by_kernel = {(name, mode, ctrl): r for name, mode, ctrl, n, r in rows if name in (FLEET_SERIAL, ORACLE_SERIAL)}
    print()
    print(f"fleet kernel vs its per-vehicle oracle, N={FLEET} on one core (speed-up, same run):")
    for mode, ctrl in MODES_CONTROLLERS:
        fleet, oracle = by_kernel.get((FLEET_SERIAL, mode, ctrl)), by_kernel.get((ORACLE_SERIAL, mode, ctrl))
        if fleet is not None and oracle is not None:
            print(f"  {mode + '/' + ctrl:<22} {fleet['per_wall_s'] / oracle['per_wall_s']:5.2f}x per wall-s, "
                  f"{fleet['per_cpu_s'] / oracle['per_cpu_s']:5.2f}x per CPU-s")
    ours = {(mode, ctrl, n): r for name, mode, ctrl, n, r in rows
            if name not in (ROTORPY, FLEET_SERIAL, ORACLE_SERIAL)}
    print()
    print("cost per vehicle-second relative to reduced, same controller and N (time ratio; target full <= 1.5x):")
    for (mode, ctrl, n), r in ours.items():
        base = ours.get(("reduced", "thesis" if ctrl == "geometric" else ctrl, n))
        if mode != "reduced" and base is not None:
            print(f"  {mode + '/' + ctrl:<22} N={n:<3} {base['per_wall_s'] / r['per_wall_s']:5.2f}x per wall-s, "
                  f"{base['per_cpu_s'] / r['per_cpu_s']:5.2f}x per CPU-s"
                  + ("  (vs reduced/thesis)" if ctrl == "geometric" else ""))
    theirs = next((r for name, _, _, _, r in rows if name == ROTORPY), None)
    if theirs is not None:
        print()
        print("throughput relative to RotorPy (target >= 100x):")
        for (mode, ctrl, n), r in ours.items():
            print(f"  {mode + '/' + ctrl:<22} N={n:<3} {r['per_wall_s'] / theirs['per_wall_s']:8.1f}x per wall-s, "
                  f"{r['per_cpu_s'] / theirs['per_cpu_s']:8.1f}x per CPU-s")
        print(f"RotorPy position tracking error at the end of its best round: {theirs['tracking_error_m']:.3f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
