"""Run outputs shared by every engine: ``trajectories.csv``, ``metrics.csv``, ``summary.json``,
``config.yaml`` in one run directory (the format other tools and checks read).
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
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
ATTACKER_AGENT_ID = -1  # the attacker's row id in trajectories.csv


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


class RunWriter:
    """Streams per-step rows to CSV files as the run goes (nothing is lost if it is cut short)."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._traj_file = open(self.out_dir / "trajectories.csv", "w", newline="")  # noqa: SIM115
        self._metric_file = open(self.out_dir / "metrics.csv", "w", newline="")  # noqa: SIM115
        self._traj = csv.writer(self._traj_file)
        self._metrics = csv.writer(self._metric_file)
        self._traj.writerow(TRAJECTORY_COLUMNS)
        self._metrics.writerow(METRIC_COLUMNS)

    def write_config(self, yaml_text: str) -> None:
        (self.out_dir / "config.yaml").write_text(yaml_text)

    def write_step(self, t: float, agent_ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                   zones: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray,
                   attacker: tuple[np.ndarray, np.ndarray] | None, metrics: dict[str, float]) -> None:
        """One step: a row per UAV (ENU, zone, its estimates), one for the attacker, one metrics row."""
        ts = _fmt(t)
        rows = []
        for i, k in enumerate(agent_ids):
            rows.append([ts, int(k), "uav", *map(_fmt, positions[i]), *map(_fmt, velocities[i]), int(zones[i]),
                         *map(_fmt, w_food[i]), *map(_fmt, w_attacker[i])])
        if attacker is not None:
            pos, vel = attacker
            rows.append([ts, ATTACKER_AGENT_ID, "attacker", *map(_fmt, pos), *map(_fmt, vel), "",
                         "", "", "", "", "", ""])
        self._traj.writerows(rows)
        self._metrics.writerow([ts] + [_fmt(metrics.get(c, math.nan)) for c in METRIC_COLUMNS[1:]])

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_summary(self.out_dir, summary)

    def close(self) -> None:
        for f in (self._traj_file, self._metric_file):
            if not f.closed:
                f.close()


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
