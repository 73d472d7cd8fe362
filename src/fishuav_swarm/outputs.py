"""Run outputs shared by every engine: ``trajectories.csv``, ``metrics.csv``, ``summary.json``,
``config.yaml`` in one run directory (the format other tools and checks read).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

TRAJECTORY_COLUMNS = ["t", "agent", "role", "x", "y", "z", "vx", "vy", "vz", "zone",
                      "wf_x", "wf_y", "wf_z", "wp_x", "wp_y", "wp_z"]
METRIC_COLUMNS = ["t", "alive", "captured_total", "min_separation", "median_neighbor_distance",
                  "zone_1", "zone_2", "zone_3", "zone_4", "msd_target_diffusion", "msd_target_noncooperative",
                  "msd_attacker_diffusion", "msd_attacker_noncooperative", "algebraic_connectivity",
                  "saturation_fraction", "mean_speed", "centroid_to_target", "velocity_tracking_rms",
                  "wind_x", "wind_y", "wind_z", "target_x", "target_y", "target_z", "tracking_lag",
                  "min_clearance", "obstacle_collisions", "order", "polarisation", "union", "safety"]
ATTACKER_AGENT_ID = -1  # the attacker's row id in trajectories.csv (attacker j: -1 - j, SPEC §8.3)


def attacker_agent_id(index: int) -> int:
    """trajectories.csv ``agent`` of attacker ``index``: −1 − index (attacker 0 = −1, the thesis's)."""
    return ATTACKER_AGENT_ID - int(index)


def pack_trajectory_columns(attackers: int) -> list[str]:
    """trajectories.csv columns after ``wp_z`` for K > 1 attackers: each UAV's estimate of attacker j ≥ 1."""
    return [f"wp{j}_{axis}" for j in range(1, attackers) for axis in "xyz"]


def pack_metric_columns(attackers: int) -> list[str]:
    """metrics.csv columns after the standard ones for K > 1 attackers (SPEC §8.3): cumulative captures and
    attacker-estimate MSD per attacker."""
    if attackers <= 1:
        return []
    return ([f"captured_by_{j}" for j in range(attackers)]
            + [f"msd_attacker_{j}_{kind}" for j in range(attackers) for kind in ("diffusion", "noncooperative")])


def default_run_dir(scenario: str, root: str | Path = "runs") -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{stamp}-{scenario}"


def _fmt(value: float) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else repr(float(value))


def write_summary(out_dir: Path, summary: dict[str, Any]) -> None:
    """Write ``summary.json`` atomically (a reader never sees half a file)."""
    tmp = Path(out_dir) / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, sort_keys=False))
    tmp.replace(Path(out_dir) / "summary.json")


def estimates_by_uav(w_attacker: np.ndarray, uavs: int) -> np.ndarray:
    """A step's attacker estimates as (B, K, 3) (given (B, K, 3), (B, 3) or flat); a step without UAVs (every one
    lost, or none heard from in a ROS run) has none: (0, 1, 3), so that only its attacker rows are written."""
    if uavs == 0:
        return np.zeros((0, 1, 3))
    return np.asarray(w_attacker, dtype=float).reshape(uavs, -1, 3)


class RowWriter:
    """Streams per-step rows to CSV files through ``csv.writer``, a row and a value at a time.

    The exact oracle of :class:`RunWriter` (which writes the same bytes in blocks of steps): kept for the
    tests that compare the two.
    """

    def __init__(self, out_dir: Path, attackers: int = 1) -> None:
        self.out_dir = Path(out_dir)
        self.attackers = int(attackers)
        self.metric_columns = METRIC_COLUMNS + pack_metric_columns(self.attackers)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._traj_file = open(self.out_dir / "trajectories.csv", "w", newline="")  # noqa: SIM115
        self._metric_file = open(self.out_dir / "metrics.csv", "w", newline="")  # noqa: SIM115
        self._traj = csv.writer(self._traj_file)
        self._metrics = csv.writer(self._metric_file)
        self._traj.writerow(TRAJECTORY_COLUMNS + pack_trajectory_columns(self.attackers))
        self._metrics.writerow(self.metric_columns)

    def write_config(self, yaml_text: str) -> None:
        (self.out_dir / "config.yaml").write_text(yaml_text)

    def write_step(self, t: float, agent_ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                   zones: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray,
                   attacker: tuple[np.ndarray, np.ndarray] | None, metrics: dict[str, float]) -> None:
        """One step: a row per UAV (ENU, zone, its estimates), one per attacker, one metrics row.

        ``w_attacker`` (B, K, 3) (or (B, 3) for one attacker); ``attacker``: (positions, velocities), each (K, 3)
        or (3,), or None.
        """
        ts = _fmt(t)
        rows = []
        w_attacker = estimates_by_uav(w_attacker, len(agent_ids))
        extra = self.attackers - 1
        for i, k in enumerate(agent_ids):
            row = [ts, int(k), "uav", *map(_fmt, positions[i]), *map(_fmt, velocities[i]), int(zones[i]),
                   *map(_fmt, w_food[i]), *map(_fmt, w_attacker[i, 0])]
            for j in range(1, 1 + extra):
                row.extend(map(_fmt, w_attacker[i, j]) if j < w_attacker.shape[1] else ("", "", ""))
            rows.append(row)
        if attacker is not None:
            pos, vel = (np.asarray(a, dtype=float).reshape(-1, 3) for a in attacker)
            for j in range(pos.shape[0]):
                rows.append([ts, attacker_agent_id(j), "attacker", *map(_fmt, pos[j]), *map(_fmt, vel[j]), "",
                             "", "", "", "", "", ""] + [""] * (3 * extra))
        self._traj.writerows(rows)
        self._metrics.writerow([ts] + [_fmt(metrics.get(c, math.nan)) for c in self.metric_columns[1:]])

    def flush(self) -> None:
        for f in (self._traj_file, self._metric_file):
            if not f.closed:
                f.flush()

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_summary(self.out_dir, summary)

    def close(self) -> None:
        for f in (self._traj_file, self._metric_file):
            if not f.closed:
                f.close()


BLOCK_STEPS = 25  # RunWriter: steps formatted and written at once
BLOCK_SECONDS = 2.0  # ... and at most this long (wall clock) between writes, for a live run


@dataclasses.dataclass
class _Step:
    """One step held by :class:`RunWriter` until its block is written."""

    ts: str
    ids: np.ndarray
    floats: np.ndarray  # (B + K, 9 + 3 max(K, 1)) the float cells of the rows, NaN where a cell is empty
    literal_nan: np.ndarray | None  # (B + K, columns) cells whose NaN the oracle writes as "nan" (None: none)
    zones: np.ndarray  # (B,)
    attackers: int  # rows after the UAVs'
    metrics: list[Any]


class RunWriter(RowWriter):
    """Streams per-step rows to CSV files as the run goes, in blocks: the bytes of :class:`RowWriter`.

    ``write_step`` keeps the step's arrays; every ``block_steps`` steps (or ``block_seconds`` of wall time)
    the block is formatted at once (``repr`` of every float through one ``map``, the rows joined from an
    object array) and written. :meth:`flush` and :meth:`close` write what is held, so a run that ends, is
    interrupted (``KeyboardInterrupt``) or fails loses nothing; only a killed process loses its last block.

    ``process``: format and write the blocks in a child process (forked where :func:`fork_is_safe`, else
    spawned; it ignores SIGINT, finishes what it was sent, and quits when this process is gone): ``repr`` of
    N = 1000 rows of floats costs milliseconds per step, which then run on another core. The blocks go through
    a pipe (no feeder thread here). :meth:`close` waits for it and raises if it failed.
    """

    def __init__(self, out_dir: Path, attackers: int = 1, *, block_steps: int = BLOCK_STEPS,
                 block_seconds: float | None = BLOCK_SECONDS, process: bool = False) -> None:
        if block_steps < 1:
            raise ValueError(f"block_steps must be >= 1, got {block_steps!r}")
        super().__init__(out_dir, attackers)
        self.block_steps = int(block_steps)
        self.block_seconds = block_seconds
        self._held: list[_Step] = []
        self._last_write = time.monotonic()
        self._estimates = max(self.attackers, 1)  # attacker-estimate columns per row (wp_*: one even with K = 0)
        self._float_columns = 9 + 3 * self._estimates
        self._worker = self._blocks = None
        if process:
            import multiprocessing  # noqa: PLC0415

            for f in (self._traj_file, self._metric_file):  # the headers; the child appends the rows
                f.close()
            context = multiprocessing.get_context("fork" if fork_is_safe() else "spawn")
            child_end, self._blocks = context.Pipe(duplex=False)
            self._worker = context.Process(target=_block_worker, name=f"RunWriter[{self.out_dir.name}]",
                                           args=(child_end, self._blocks, str(self._traj_file.name),
                                                 str(self._metric_file.name), os.getpid()), daemon=True)
            self._worker.start()
            child_end.close()

    def write_step(self, t: float, agent_ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                   zones: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray,
                   attacker: tuple[np.ndarray, np.ndarray] | None, metrics: dict[str, float]) -> None:
        """As :meth:`RowWriter.write_step`; the rows are written with the step's block."""
        b = len(agent_ids)
        w_attacker = estimates_by_uav(w_attacker, b)
        known = min(w_attacker.shape[1], self._estimates)
        pos = vel = None
        k = 0
        if attacker is not None:
            pos, vel = (np.asarray(a, dtype=float).reshape(-1, 3) for a in attacker)
            k = pos.shape[0]
        floats = np.full((b + k, self._float_columns), np.nan)
        literal_nan = None
        for column, values in ((0, positions), (3, velocities), (6, w_food)):
            values = np.asarray(values)
            floats[:b, column:column + 3] = values[:b]
            if values.dtype != np.float64:  # the oracle's _fmt writes the NaN of a non-float64 value as "nan"
                if literal_nan is None:
                    literal_nan = np.zeros(floats.shape, dtype=bool)
                literal_nan[:b, column:column + 3] = np.isnan(floats[:b, column:column + 3])
        floats[:b, 9:9 + 3 * known] = w_attacker[:, :known].reshape(b, 3 * known)
        if k:
            floats[b:, 0:3], floats[b:, 3:6] = pos, vel
        values = [metrics.get(c, math.nan) for c in self.metric_columns[1:]]
        self._held.append(_Step(_fmt(t), np.array(agent_ids), floats, literal_nan, np.array(zones)[:b], k, values))
        if len(self._held) >= self.block_steps or (
                self.block_seconds is not None and time.monotonic() - self._last_write >= self.block_seconds):
            self.flush()

    def flush(self) -> None:
        """Format and write the steps held (or send them to the child process), then flush the files."""
        if self._held and self._worker is not None:
            held, self._held = self._held, []
            self._blocks.send(held)
        elif self._held and not self._traj_file.closed:
            held, self._held = self._held, []
            self._traj_file.write(_trajectory_text(held))
            self._metric_file.write(_metric_text(held))
        self._last_write = time.monotonic()
        super().flush()

    def close(self) -> None:
        """Write what is held and close the files (with ``process``: wait for the child's last block)."""
        self.flush()
        worker, self._worker = self._worker, None
        if worker is not None:
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                self._blocks.send(None)
            self._blocks.close()
            worker.join()
            if worker.exitcode != 0:
                raise RuntimeError(f"the CSV writer process of {self.out_dir} failed (exit code {worker.exitcode})")
        super().close()


def _block_worker(blocks: Any, parent_end: Any, trajectory_path: str, metric_path: str, parent: int) -> None:
    """The child of ``RunWriter(process=True)``: append every block it is sent until None (or its parent is gone)."""
    import signal  # noqa: PLC0415

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent closes us
    if parent_end is not None:
        parent_end.close()  # a forked child holds the parent's end too: without this, no end of file
    with open(trajectory_path, "a", newline="") as trajectories, open(metric_path, "a", newline="") as metrics:
        while True:
            if not blocks.poll(1.0):
                if os.getppid() != parent:
                    return
                continue
            try:
                held = blocks.recv()
            except EOFError:
                return
            if held is None:
                return
            trajectories.write(_trajectory_text(held))
            metrics.write(_metric_text(held))
            trajectories.flush()
            metrics.flush()


def fork_is_safe() -> bool:
    """Whether this process may fork a worker: ``fork`` exists, no other Python thread runs (a fork copies only
    the calling thread, and any lock another one holds), and it is not a daemonic ``multiprocessing`` worker."""
    import multiprocessing  # noqa: PLC0415
    import threading  # noqa: PLC0415

    return ("fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
            and not multiprocessing.current_process().daemon)


def _trajectory_text(held: list[_Step]) -> str:
    """The trajectories.csv rows of ``held``: every step's UAV rows, then its attacker rows (the cells formatted by
    compiled code, :func:`fishuav_swarm.float_text.trajectory_lines`; the bytes of :func:`_trajectory_text_oracle`)."""
    from fishuav_swarm.float_text import trajectory_lines  # noqa: PLC0415 (numba: only where rows are written)

    floats = np.concatenate([s.floats for s in held])
    step_rows = [len(s.floats) for s in held]
    uav = np.concatenate([np.arange(len(s.floats)) < len(s.ids) for s in held])
    agent = np.empty(len(floats), dtype=np.int64)
    agent[uav] = np.concatenate([s.ids for s in held]).astype(np.int64)
    agent[~uav] = [attacker_agent_id(j) for s in held for j in range(s.attackers)]
    zone = np.zeros(len(floats), dtype=np.int64)
    zone[uav] = np.concatenate([s.zones for s in held]).astype(np.int64)
    empty = np.isnan(floats)
    if any(s.literal_nan is not None for s in held):
        empty &= ~np.concatenate([np.zeros(s.floats.shape, dtype=bool) if s.literal_nan is None
                                  else s.literal_nan for s in held])
    return trajectory_lines([s.ts for s in held], np.repeat(np.arange(len(held)), step_rows), agent, uav, zone,
                            floats, empty)


def _trajectory_text_oracle(held: list[_Step]) -> str:
    """:func:`_trajectory_text` through ``repr`` and object arrays (the exact oracle, kept for the tests)."""
    floats = np.concatenate([s.floats for s in held])
    rows, f = floats.shape
    columns = 4 + f
    cells = np.empty((rows, columns), dtype=object)
    step_rows = [len(s.floats) for s in held]
    cells[:, 0] = np.repeat(np.array([s.ts for s in held], dtype=object), step_rows)
    uav = np.concatenate([np.arange(len(s.floats)) < len(s.ids) for s in held])
    agent = np.empty(rows, dtype=object)
    agent[uav] = list(map(str, np.concatenate([s.ids for s in held]).astype(np.int64).tolist()))
    agent[~uav] = [str(attacker_agent_id(j)) for s in held for j in range(s.attackers)]
    cells[:, 1] = agent
    cells[:, 2] = np.where(uav, "uav", "attacker").astype(object)
    zone = np.full(rows, "", dtype=object)
    zone[uav] = list(map(str, np.concatenate([s.zones for s in held]).astype(np.int64).tolist()))
    empty = np.isnan(floats)
    if any(s.literal_nan is not None for s in held):
        empty &= ~np.concatenate([np.zeros(s.floats.shape, dtype=bool) if s.literal_nan is None
                                  else s.literal_nan for s in held])
    text = np.full((rows, f), "", dtype=object)
    zero = floats.view(np.int64) == 0  # +0.0 exactly (the wp_* of a run without attackers, velocities at rest)
    text[zero] = "0.0"
    other = ~(empty | zero)
    text[other] = list(map(repr, floats[other].tolist()))  # row-major, as the mask's
    cells[:, 3:9] = text[:, 0:6]
    cells[:, 9] = zone
    cells[:, 10:] = text[:, 6:]
    return "".join(line + "\r\n" for line in map(",".join, cells.tolist()))


def _metric_text(held: list[_Step]) -> str:
    """The metrics.csv rows of ``held`` (``_fmt`` of every value, vectorised)."""
    values = [v for s in held for v in s.metrics]
    width = len(held[0].metrics)
    floats = np.array([math.nan if v is None else float(v) for v in values], dtype=float)
    text = list(map(repr, floats.tolist()))
    for index in np.flatnonzero(np.isnan(floats)).tolist():
        value = values[index]
        if value is None or isinstance(value, float):  # _fmt: "" for None and float NaN, else repr(float(v))
            text[index] = ""
    lines = []
    for row, step in enumerate(held):
        lines.append(",".join([step.ts, *text[row * width:(row + 1) * width]]) + "\r\n")
    return "".join(lines)


def _pair(block: dict[str, Any] | None, unit: str) -> str:
    if not block:
        return "-"
    values = [block.get("diffusion"), block.get("noncooperative")]
    return " / ".join("-" if v is None else f"{v:.3f}" for v in values) + f" {unit}"


def summary_table(summary: dict[str, Any]) -> str:
    """A short human-readable table of the summary for the terminal."""
    msd = summary.get("msd") or {}
    separation = summary.get("min_separation_m")
    rows = [
        ("scenario / engine", f"{summary['scenario']} / {summary['engine']} ({summary['vehicle']})"),
        ("UAVs / seed", f"{summary['n']} / {summary['seed']}"),
        ("simulated time", f"{summary['sim_time_s']:.1f} s"),
        ("wall time / RTF", f"{summary['wall_time_s']:.2f} s / {summary['real_time_factor'] or 0:.1f}x"),
        ("reached", f"{summary['reached']}" + (f" at {summary['reach_time_s']:.1f} s"
                                                 if summary.get("reach_time_s") is not None else "")),
        ("captured", f"{len(summary['captured'])} {summary['captured']}"),
        ("min separation", "-" if separation is None else f"{separation:.2f} m"),
        ("MSD target diff / nc", _pair(msd.get("target"), "m^2")),
        ("MSD attacker diff / nc", _pair(msd.get("attacker"), "m^2")),
        ("rotor saturation", "-" if summary.get("saturation_fraction") is None
         else f"{100 * summary['saturation_fraction']:.2f} %"),
        ("velocity tracking RMS", "-" if summary.get("velocity_tracking_rms_m_s") is None
         else f"{summary['velocity_tracking_rms_m_s']:.3f} m/s"),
    ]
    pack = summary.get("attackers") or []
    if len(pack) > 1:  # SPEC §8.3
        rows.append(("captures by attacker", ", ".join(f"{a['name']} ({a['tactic']}) {a['captures']}" for a in pack)))
    wind = summary.get("wind")
    if wind:
        mean = ", ".join("-" if v is None else f"{v:.2f}" for v in wind["mean_m_s"])
        rows.append(("mean wind (ENU)", f"({mean}) m/s, gusts {wind['gust_std_m_s']} m/s"))
    rows += [
        ("lost agents", f"{summary.get('lost_agents', [])}"),
        ("interrupted", f"{summary.get('interrupted', False)}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k.ljust(width)}  {v}" for k, v in rows)
