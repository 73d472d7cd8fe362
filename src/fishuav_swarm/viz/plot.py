"""``python -m fishuav_swarm.plot RUN_DIR``: figures, a GIF and a Markdown report of one run directory.

Reads what :mod:`fishuav_swarm.run` writes (``trajectories.csv``, ``metrics.csv``, ``summary.json``,
``config.yaml``) and writes, by default to ``RUN_DIR/figures``:

* ``snapshots.png``: six 3-D snapshots evenly spaced over the run, like thesis Figs 5.3–5.22
  (circles = UAVs coloured by zone, × = target, □ = attacker with its danger sphere r_p);
* ``trajectories_3d.png``: every UAV's path (3-D and top view), the attacker's path, the target;
* ``timeseries.png``: zone counts, survivors (with an attacker), separation, estimation MSD (diffusion vs
  non-cooperative), speed, distance (and, when the run has them, wind, the clearance to the obstacles and
  the tracking of a moving target);
* ``report.md``: the summary as a table with the images embedded;
* ``flight.gif``: the whole flight (≤ 150 frames), unless ``--no-animation`` or Pillow is missing; with
  ``--animation background`` (what ``python -m fishuav_swarm.run`` does by default) a detached process renders
  it after the rest is written (:func:`start_animation`), under a temporary name renamed when complete.

Obstacles (SPEC §8.2, ``world.obstacles`` of ``config.yaml``) are drawn as translucent grey surfaces in the
snapshots, the trajectories and the GIF, cut to the scene's box (a ±100 m "infinite" pillar ends at the
plot's z limits); a moving target (SPEC §8.1, metrics ``target_x/y/z``) is drawn as its path so far (green)
and a × where it is. ``timeseries.png`` then gains a ``clearance`` panel (minimum φ_o − r_b, the contact
line at 0, collisions marked) and a ``tracking`` panel (tracking lag, fleet centroid to the target), and
``report.md`` rows for obstacle collisions, minimum clearance, target motion and tracking lag. A run
without obstacles or a moving target plots as before.

A run may have K >= 1 attackers: attacker ``j`` has the rows of agent ``-1 - j`` in ``trajectories.csv``
(role ``attacker``) and is drawn in its own colour (:func:`attacker_color`, the palette of
:data:`fishuav_msgs_py.markers.ATTACKER_COLORS`, copied as :data:`ATTACKER_PALETTE`; attacker 0 in the
one-attacker purple) with its danger sphere, and named in the legends by ``summary.json`` ``attackers[j].name``
(else ``attacker <j>``). The ``survivors`` panel then draws one cumulative-capture line per attacker (metrics
``captured_by_<j>``) and the attacker MSD panel one pair of lines per attacker (``msd_attacker_<j>_diffusion`` /
``_noncooperative``). A one-attacker run draws the snapshots, trajectories and animation as before packs of
attackers existed; its ``timeseries.png`` gains the ``survivors`` panel (metrics ``alive``, ``captured_total``).

Only the Agg canvas is used (no pyplot, no global backend switch). Speed (issue 16): the CSVs are read by numpy's
C parser; the six snapshots are drawn by one 3-D axes moved from panel to panel, its decorations rendered once
and stamped into each (:func:`plot_snapshots`); the paths of the trajectories figure are one collection per
view; titles and y labels are placed without laying out the ticks again; the PNGs are encoded unfiltered at
zlib level 1 (:func:`png_bytes`); on two CPUs a forked process draws ``timeseries.png`` while this one draws
the 3-D figures (:func:`write_figures`); the GIF redraws only what moves over a saved background (blitting) and
quantises every frame to one palette. Exit codes: 0 written, 2 not a run directory (or bad flags).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import importlib.util
import json
import math
import os
import select
import signal
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import yaml
from matplotlib import colormaps
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection, LineCollection, PatchCollection
from matplotlib.colors import to_hex, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator
from matplotlib.transforms import offset_copy
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

ZONE_STYLE = {  # zone -> (legend label, colour)
    1: ("I forage", "#2ca02c"),
    2: ("II hold", "#d4a017"),  # yellow, as the zone II markers (fishuav_msgs_py.markers)
    3: ("III recede", "#ff7f0e"),
    4: ("IV flee", "#d62728"),
}
ATTACKER_COLOR = "#7b2cbf"  # attacker 0 (the one of a one-attacker run)
SURVIVOR_COLOR = "black"
TARGET_COLOR = "black"
CAPTURE_COLOR = "#d62728"  # capture-time lines
GONE_COLOR = "#333333"  # last position of a captured / lost UAV
OBSTACLE_COLOR = "#8c8c8c"  # translucent grey surfaces (SPEC §8.2)
OBSTACLE_ALPHA = 0.30
TARGET_PATH_COLOR = "#1b7837"  # green, as the target_path markers
COLLISION_COLOR = "#d62728"
OBSTACLE_KINDS = ("sphere", "cylinder", "box")  # index = kind, as fishuav_swarm.core.obstacles
SPHERE_KIND, CYLINDER_KIND, BOX_KIND = 0, 1, 2
CYLINDER_SEGMENTS = 16  # facets around a cylinder
SPHERE_SEGMENTS = 16  # facets around a sphere (half as many from pole to pole)
BODY_RADIUS = 0.3  # m, world.body_radius default (SPEC §8.2 r_b)
SNAPSHOT_COUNT = 6
MAX_FRAMES = 150
TRAIL_S = 10.0  # s of path drawn behind each UAV in snapshots and the animation
DEFAULTS = {"attacker_radius": 10.0, "separation_radius": 4.0, "ideal_distance": 6.0, "v_max": 2.0}
FIGURE_NAMES = ("snapshots.png", "trajectories_3d.png", "timeseries.png")
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's safe loader when PyYAML has it (7x faster)


# attacker j -> RGBA of its cube in the ROS markers: fishuav_msgs_py.markers.ATTACKER_COLORS, copied (test_pack_viz
# checks they are equal) because importing that module brings the ROS message types and numba (0.5-2 s of
# ``python -m fishuav_swarm.plot`` and of the background GIF), of which the figures need only these six colours
ATTACKER_PALETTE: tuple[tuple[float, float, float, float], ...] = (
    (0.48, 0.17, 0.75, 1.0),  # purple (markers.ATTACKER_COLOR)
    (0.835, 0.369, 0.000, 1.0),  # vermillion #D55E00
    (0.000, 0.620, 0.451, 1.0),  # bluish green #009E73
    (0.337, 0.706, 0.914, 1.0),  # sky blue #56B4E9
    (0.800, 0.475, 0.655, 1.0),  # reddish purple #CC79A7
    (0.941, 0.894, 0.259, 1.0),  # yellow #F0E442
)


def attacker_color(j: int) -> str:
    """Matplotlib colour of attacker ``j``: :data:`ATTACKER_COLOR` for 0, then the markers' palette (cycling)."""
    entry = int(j) % len(ATTACKER_PALETTE)
    return ATTACKER_COLOR if entry == 0 else to_hex(ATTACKER_PALETTE[entry][:3])


class NotARunError(ValueError):
    """The directory does not hold the outputs of ``python -m fishuav_swarm.run``."""


@dataclasses.dataclass
class RunData:
    """One run directory, loaded into arrays indexed (step, agent column)."""

    run_dir: Path
    times: np.ndarray  # (T,) s
    agent_ids: np.ndarray  # (N,) UAV ids, ascending; column j of the arrays below is agent_ids[j]
    positions: np.ndarray  # (T, N, 3) m ENU, NaN where the UAV has no row (captured, lost)
    zones: np.ndarray  # (T, N) zone 1..4, 0 where absent
    attacker: np.ndarray | None  # (T, 3) m attacker 0, NaN where absent; None if the run has no attacker rows
    metrics: dict[str, np.ndarray]  # metrics.csv column -> (M,) floats, NaN where empty
    summary: dict[str, Any]
    params: dict[str, dict[str, Any]]  # config.yaml ros__parameters ({} if missing)
    target: np.ndarray | None  # (3,) m, mission.target
    obstacles: Any = None  # fishuav_swarm.core.obstacles.Obstacles of config.yaml (None: none, or not loadable)
    target_track: np.ndarray | None = None  # (T, 3) m, a moving target at each step (metrics target_x/y/z)
    attackers: np.ndarray | None = None  # (K, T, 3) m, attacker j (agent -1 - j) at each step, NaN where absent

    def __post_init__(self) -> None:
        if self.attackers is None and self.attacker is not None:
            self.attackers = self.attacker[None]

    @property
    def attacker_count(self) -> int:
        """K, the attackers in ``trajectories.csv`` (0 without an attacker)."""
        return 0 if self.attackers is None else len(self.attackers)

    def attacker_name(self, j: int) -> str:
        """Legend name of attacker ``j``: summary.json ``attackers[j].name``, else ``attacker <j>``."""
        entries = self.summary.get("attackers")
        if isinstance(entries, list) and j < len(entries) and isinstance(entries[j], dict) and entries[j].get("name"):
            return str(entries[j]["name"])
        return f"attacker {j}"

    @property
    def body_radius(self) -> float:
        value = (self.params.get("world") or {}).get("body_radius")
        return float(BODY_RADIUS if value is None else value)

    @property
    def target_path(self) -> np.ndarray | None:
        """(P, 3) m, the moving target's positions over the run (None: a static target)."""
        if self.target_track is None:
            return None
        return self.target_track[np.isfinite(self.target_track[:, 0])]

    @property
    def scenario(self) -> str:
        return str(self.summary.get("scenario") or self.params.get("mission", {}).get("scenario") or "run")

    def swarm_param(self, key: str) -> float:
        value = self.params.get("swarm", {}).get(key)
        return float(DEFAULTS[key] if value is None else value)

    @property
    def gone(self) -> dict[int, tuple[float, np.ndarray, str]]:
        """Column -> (time, last position, "captured" | "lost") for UAVs whose rows stop before the end."""
        captured = {int(c["agent"]) for c in self.summary.get("captures") or []} | {
            int(a) for a in self.summary.get("captured") or []}
        out = {}
        present = np.isfinite(self.positions[:, :, 0])
        for j in range(len(self.agent_ids)):
            rows = np.flatnonzero(present[:, j])
            if rows.size and rows[-1] < len(self.times) - 1:
                kind = "captured" if int(self.agent_ids[j]) in captured or not self.summary else "lost"
                out[j] = (float(self.times[rows[-1]]), self.positions[rows[-1], j].copy(), kind)
        return out


# --------------------------------------------------------------------------------------------- loading


def _floats(values: Sequence[str]) -> np.ndarray:
    return np.array([float(v) if v not in ("", "nan") else math.nan for v in values], dtype=float)


def _fill_blanks(line: str) -> str:
    """A CSV row with every empty field written ``nan`` (numpy's parser rejects empty fields)."""
    if ",," in line or line.startswith(",") or line.endswith(","):
        return ",".join(field or "nan" for field in line.split(","))
    return line


def _read_csv(path: Path, numeric: Sequence[str], text: Sequence[str] = (),
              blank: dict[str, float] | None = None) -> tuple[list[str], dict[str, np.ndarray]]:
    """(header, column -> array) of the named columns of a CSV file, parsed by numpy's C reader.

    ``numeric`` columns become floats (an empty field: ``blank[name]``, else NaN), ``text`` columns strings;
    a named column the header lacks is left out. Rows without exactly the header's field count (a
    half-written last row of a killed run) are dropped. Raises ValueError on a field that is not a number.
    """
    lines = path.read_text().split("\n")  # universal newlines: the csv module's \r\n is \n here
    header = lines[0].split(",") if lines[0] else []
    return header, parse_csv_rows(header, lines[1:], numeric, text, blank)


def parse_csv_rows(header: list[str], lines: Sequence[str], numeric: Sequence[str], text: Sequence[str] = (),
                   blank: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """:func:`_read_csv`'s columns of the data ``lines`` (no header, no line ends) under ``header``; each line
    is parsed on its own, so the rows of a file parsed in pieces are those of the file parsed at once."""
    commas = len(header) - 1
    body = [line for line in lines if line.count(",") == commas and line]
    col = {name: i for i, name in enumerate(header)}
    out: dict[str, np.ndarray] = {name: np.array([]) for name in numeric if name in col}
    usecols = [col[name] for name in out]
    if body and usecols:
        blank = {col[name]: value for name, value in (blank or {}).items() if name in out}
        converters = {i: (lambda field, value=value: float(field) if field else value) for i, value in blank.items()}
        try:  # fields of the columns not read may be empty
            table = np.loadtxt(body, delimiter=",", usecols=usecols, comments=None, dtype=float, ndmin=2,
                               converters=converters or None)
        except ValueError:  # an empty field (NaN) in one of these, or not a number (raised again here)
            table = np.loadtxt([_fill_blanks(line) for line in body], delimiter=",", usecols=usecols, comments=None,
                               dtype=float, ndmin=2, converters=converters or None)
        out = {name: table[:, j] for j, name in enumerate(out)}
    for name in text:
        if name in col:
            i = col[name]
            out[name] = np.array([line.split(",", i + 1)[i] for line in body], dtype=str)
    return out


TRAJECTORY_COLUMNS = {"numeric": ("t", "agent", "x", "y", "z", "zone"), "text": ("role",), "blank": {"zone": 0.0}}
"""What :func:`load_run` reads of trajectories.csv (every column of metrics.csv is read, as numbers)."""

CsvTables = dict[str, tuple[list[str], dict[str, np.ndarray]]]  # file name -> (header, columns)


def load_run(run_dir: str | Path, tables: CsvTables | None = None) -> RunData:
    """Read a run directory; raises :class:`NotARunError` saying what is missing.

    ``tables``: trajectories.csv and metrics.csv already parsed (:class:`~fishuav_swarm.viz.run_tail.RunTail`
    reads them while the run is written), as :func:`_read_csv` returns them; the rest is read here.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise NotARunError(f"{run_dir} is not a directory")
    traj_path, metrics_path = run_dir / "trajectories.csv", run_dir / "metrics.csv"
    for path in (traj_path, metrics_path):
        if not path.is_file():
            raise NotARunError(f"{run_dir} is not a run directory: no {path.name} "
                               "(expected the output of python -m fishuav_swarm.run)")
    try:
        header, columns = (tables["trajectories.csv"] if tables else
                           _read_csv(traj_path, TRAJECTORY_COLUMNS["numeric"], TRAJECTORY_COLUMNS["text"],
                                     blank=TRAJECTORY_COLUMNS["blank"]))
    except ValueError as exc:
        raise NotARunError(f"{traj_path} is not a fishuav trajectories file ({exc})") from exc
    missing = [c for c in ("t", "agent", "x", "y", "z") if c not in header]
    if missing:
        raise NotARunError(f"{traj_path} has no column {missing[0]!r}: not a fishuav trajectories file")
    count = len(columns["t"])
    if not count:
        raise NotARunError(f"{traj_path} has no rows (the run stopped before its first step)")
    t = columns["t"]
    agent = columns["agent"].astype(int)
    xyz = np.stack([columns[c] for c in ("x", "y", "z")], axis=1)
    zone = np.nan_to_num(columns["zone"]).astype(int) if "zone" in columns else np.ones(count, dtype=int)
    role = columns["role"] if "role" in columns else np.where(agent < 0, "attacker", "uav")
    times, step = np.unique(np.round(t, 6), return_inverse=True)
    uav = role == "uav"
    if not uav.any():
        raise NotARunError(f"{traj_path} has no UAV rows")
    agent_ids, column = np.unique(agent[uav], return_inverse=True)
    positions = np.full((len(times), len(agent_ids), 3), np.nan)
    zones = np.zeros((len(times), len(agent_ids)), dtype=int)
    positions[step[uav], column] = xyz[uav]
    zones[step[uav], column] = zone[uav]
    is_attacker = role == "attacker"
    attacker = attackers = None
    if is_attacker.any():  # attacker j is agent -1 - j
        index = np.maximum(-1 - agent[is_attacker], 0)
        attackers = np.full((int(index.max()) + 1, len(times), 3), np.nan)
        attackers[index, step[is_attacker]] = xyz[is_attacker]
        attacker = attackers[0]

    if tables:
        names = tables["metrics.csv"][0]
    else:
        with open(metrics_path, newline="") as f:
            names = next(csv.reader(f), [])
    if "t" not in names:
        raise NotARunError(f"{metrics_path} has no column 't': not a fishuav metrics file")
    try:
        metrics = tables["metrics.csv"][1] if tables else _read_csv(metrics_path, names)[1]
    except ValueError as exc:
        raise NotARunError(f"{metrics_path} is not a fishuav metrics file ({exc})") from exc
    summary: dict[str, Any] = {}
    if (run_dir / "summary.json").is_file():
        try:
            summary = json.loads((run_dir / "summary.json").read_text()) or {}
        except json.JSONDecodeError as exc:
            raise NotARunError(f"{run_dir / 'summary.json'} is not valid JSON ({exc})") from exc
    params: dict[str, dict[str, Any]] = {}
    if (run_dir / "config.yaml").is_file():
        try:
            document = yaml.load((run_dir / "config.yaml").read_text(), Loader=YAML_LOADER) or {}
        except yaml.YAMLError as exc:
            raise NotARunError(f"{run_dir / 'config.yaml'} is not valid YAML ({exc})") from exc
        for node in document.values() if isinstance(document, dict) else []:
            if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
                params = node["ros__parameters"]
                break
    target = params.get("mission", {}).get("target")
    return RunData(run_dir=run_dir, times=times, agent_ids=agent_ids, positions=positions, zones=zones,
                   attacker=attacker, metrics=metrics, summary=summary, params=params,
                   target=None if target is None else np.asarray(target, dtype=float),
                   obstacles=_load_obstacles(run_dir, params), target_track=_target_track(times, metrics),
                   attackers=attackers)


def _load_obstacles(run_dir: Path, params: dict[str, Any]) -> Any:
    """The run's obstacles (``load_config(config_file=config.yaml).obstacles``); None without any.

    A config.yaml that no longer loads (an older run) falls back to its ``world.obstacles`` tree alone, and
    if that fails too the run is plotted without obstacles.
    """
    world = params.get("world")
    tree = world.get("obstacles") if isinstance(world, dict) else None
    if not tree or (isinstance(tree, dict) and set(tree) <= {"names"} and not tree.get("names")):
        return None  # runs made before SPEC §8.2, or without obstacles (names: []): no import, no config parsing
    try:
        from fishuav_swarm.config import load_config  # noqa: PLC0415 (only for runs with obstacles)

        obstacles = load_config(config_file=run_dir / "config.yaml").obstacles
    except Exception:  # noqa: BLE001 (a config of an older or newer version: try the obstacles alone)
        try:
            from fishuav_swarm.core.obstacles import obstacles_from_config  # noqa: PLC0415

            obstacles = obstacles_from_config(tree)
        except Exception:  # noqa: BLE001 (unreadable: plot without obstacles)
            return None
    return obstacles if len(obstacles) else None


def _target_track(times: np.ndarray, metrics: dict[str, np.ndarray]) -> np.ndarray | None:
    """(T, 3) the moving target at each trajectory step (the metrics row of that time), None if it is static."""
    columns = ("target_x", "target_y", "target_z")
    if not all(c in metrics for c in columns):
        return None
    xyz = np.stack([metrics[c] for c in columns], axis=1)
    ok = np.isfinite(xyz).all(axis=1)
    if not ok.any():
        return None
    t = np.round(metrics["t"][ok], 6)
    rows = np.searchsorted(t, times, side="right") - 1  # the last metrics row at or before each step
    track = xyz[ok][np.clip(rows, 0, None)]
    track[rows < 0] = np.nan
    return track


# --------------------------------------------------------------------------------------------- drawing helpers


def _figure(width: float, height: float, dpi: float | None = None) -> Figure:
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


PNG_COMPRESS_LEVEL = 1  # zlib level of the PNG figures (unfiltered rows: 3x faster than Pillow's level 3)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))


def png_bytes(rgb: np.ndarray, dpi: float) -> bytes:
    """An 8-bit RGB PNG of ``rgb`` (H, W, 3) uint8, rows unfiltered, zlib level :data:`PNG_COMPRESS_LEVEL`.

    What Pillow writes, without its per-row adaptive filter (most of its time; the figures are mostly flat
    colour, so the files are about as small): the ``pHYs`` resolution of ``dpi`` and the ``Software`` text
    matplotlib writes.
    """
    height, width = rgb.shape[:2]
    rows = np.zeros((height, 1 + 3 * width), dtype=np.uint8)  # each row: filter type 0 (none), then the pixels
    rows[:, 1:] = rgb.reshape(height, 3 * width)
    per_metre = round(dpi / 0.0254)
    software = f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"
    return b"".join((PNG_SIGNATURE,
                     _png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)),
                     _png_chunk(b"tEXt", b"Software\0" + software.encode("latin-1")),
                     _png_chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)),
                     _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), PNG_COMPRESS_LEVEL)),
                     _png_chunk(b"IEND", b"")))


def _write_png(fig: Figure, path: Path, dpi: float) -> None:
    """The canvas of ``fig`` as drawn (at ``dpi``) to an RGB PNG: the figures are opaque, so the alpha channel
    would only cost encoding time and bytes."""
    path.write_bytes(png_bytes(np.asarray(fig.canvas.buffer_rgba())[..., :3], dpi))


def _save(fig: Figure, path: Path, dpi: float) -> None:
    """``fig.savefig(path, dpi=dpi)`` as an RGB PNG (:func:`_write_png`)."""
    fig.set_dpi(dpi)
    fig.canvas.draw()
    _write_png(fig, path, dpi)


def _draw_with_aligned_ylabels(fig: Figure, axes: Sequence[Any], dpi: float) -> None:
    """Draw ``fig`` at ``dpi`` with the y labels of ``axes`` (one column) aligned, as ``fig.align_ylabels(axes)``.

    Matplotlib's alignment lays out the ticks of every sibling for every axes (quadratic in the panels), and
    even a single axis lays out its ticks twice per draw to place its label. Here the figure is drawn with the
    y labels hidden and fixed (no placement), each axes' drawn tick labels are measured, and every y label is
    drawn where the aligned one would be: ``labelpad`` left of the leftmost tick label (or spine) of the column.
    The labels lie in the left margin, over nothing else, so drawing them last gives the same pixels.
    The x labels of all but the last axes (empty: shared x) are fixed too, for the same reason.
    """
    for ax in axes:
        ax.yaxis.label.set_visible(False)
        ax.yaxis.set_label_coords(0.0, 0.5)  # fixed: no automatic placement while drawing
    for ax in axes[:-1]:
        if not ax.xaxis.label.get_text():
            ax.xaxis.set_label_coords(0.5, 0.0)
    fig.set_dpi(dpi)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    lefts = []
    for ax in axes:
        ticks = ax.yaxis.get_tightbbox(renderer)  # the tick labels (and offset text) as drawn
        spine = ax.spines["left"].get_window_extent(renderer)
        lefts.append(min(spine.x0, ticks.x0) if ticks is not None else spine.x0)
    for ax in axes:
        x = min(lefts) - ax.yaxis.labelpad * fig.dpi / 72
        ax.yaxis.set_label_coords((x - ax.bbox.x0) / ax.bbox.width, 0.5)
        ax.yaxis.label.set_visible(True)
        ax.yaxis.label.draw(renderer)


def _scene_limits(data: RunData) -> np.ndarray:
    """(3, 2) fixed axis limits: bounding box of all UAVs, the target and the attackers (with r_p), padded."""
    points = [data.positions.reshape(-1, 3)]
    if data.target_track is not None:
        points.append(data.target_path)
    elif data.target is not None:
        points.append(data.target[None, :])
    if data.attackers is not None:
        r_p = data.swarm_param("attacker_radius")
        every = data.attackers.reshape(-1, 3)
        points += [every - r_p, every + r_p]
    cloud = np.concatenate(points)
    low, high = np.nanmin(cloud, axis=0), np.nanmax(cloud, axis=0)
    pad = np.maximum(0.04 * (high - low).max(), 2.0)
    return np.stack([low - pad, high + pad], axis=1)


def _setup_3d(ax: Any, limits: np.ndarray, label_size: float = 9, zoom: float = 1.0) -> None:
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.set_zlim(*limits[2])
    spans = limits[:, 1] - limits[:, 0]
    ax.set_box_aspect(np.maximum(spans / spans.max(), 0.3), zoom=zoom)  # true scale unless very flat
    ax.set_xlabel("x (m)", fontsize=label_size, labelpad=-2)
    ax.set_ylabel("y (m)", fontsize=label_size, labelpad=-2)
    ax.set_zlabel("z (m)", fontsize=label_size, labelpad=-4)
    ax.tick_params(labelsize=label_size - 2, pad=-2)
    ax.view_init(elev=22, azim=-58)


def _sphere(center: np.ndarray, radius: float, n: int = 14) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return (center[0] + radius * np.cos(u) * np.sin(v), center[1] + radius * np.sin(u) * np.sin(v),
            center[2] + radius * np.cos(v))


def _surface_quads(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(P, 4, 3) the quadrilaterals ``plot_surface`` makes of a grid at stride 1 (as its ``polys``)."""
    grid = np.stack([x, y, z], axis=-1)
    return np.stack([grid[:-1, :-1], grid[:-1, 1:], grid[1:, 1:], grid[1:, :-1]], axis=2).reshape(-1, 4, 3)


def _box_faces(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    corners[[2, 3, 6, 7]] = corners[[3, 2, 7, 6]]  # counter-clockwise around each z level
    return [corners[f] for f in ([0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7])]


def obstacle_polygons(obstacles: Any, limits: np.ndarray) -> list[np.ndarray]:
    """The facets of every obstacle inside the scene box ``limits`` (3, 2), as (V, 3) polygons.

    Computed once per figure (the animation reuses them). Shapes are cut to the box: a box exactly, a
    cylinder to its z range inside the box (caps only where the real end is inside), and the vertices of
    a cylinder or sphere that stick out sideways are moved onto the box's faces. Obstacles entirely
    outside the box are left out.
    """
    if obstacles is None:
        return []
    low, high = limits[:, 0], limits[:, 1]
    polygons: list[np.ndarray] = []
    for row in range(len(obstacles)):
        lo, hi = np.maximum(obstacles.lo[row], low), np.minimum(obstacles.hi[row], high)
        if np.any(lo >= hi):
            continue
        kind, c, r = int(obstacles.kind[row]), obstacles.center[row], float(obstacles.radius[row])
        if kind == BOX_KIND:
            polygons += _box_faces(lo, hi)
        elif kind == CYLINDER_KIND:
            a = np.linspace(0.0, 2.0 * np.pi, CYLINDER_SEGMENTS + 1)
            ring = np.clip(np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)]), low[:2], high[:2])
            bottom = np.column_stack([ring, np.full(len(a), lo[2])])
            top = np.column_stack([ring, np.full(len(a), hi[2])])
            polygons += list(np.stack([bottom[:-1], bottom[1:], top[1:], top[:-1]], axis=1))
            if obstacles.lo[row, 2] >= low[2]:
                polygons.append(bottom[:-1])
            if obstacles.hi[row, 2] <= high[2]:
                polygons.append(top[:-1])
        else:
            grid = np.stack(_sphere(c, r, SPHERE_SEGMENTS + 1), axis=-1)  # (V, U, 3)
            grid = np.clip(grid, low, high)
            quads = np.stack([grid[:-1, :-1], grid[:-1, 1:], grid[1:, 1:], grid[1:, :-1]], axis=2)
            polygons += list(quads.reshape(-1, 4, 3))
    return polygons


def _draw_obstacles(ax: Any, polygons: list[np.ndarray]) -> None:
    """One translucent, shaded collection of every obstacle facet, under the fleet (drawn first)."""
    ax.computed_zorder = False  # UAVs, paths and markers stay visible through and in front of the surfaces
    if polygons:
        color = to_rgba(OBSTACLE_COLOR, OBSTACLE_ALPHA)  # no visible edges (shade=True needs a colour)
        ax.add_collection3d(Poly3DCollection(polygons, facecolors=color, edgecolors=color, linewidths=0.0,
                                             shade=True, zorder=0.5), autolim=False)


def _obstacle_patches(obstacles: Any) -> PatchCollection:
    """The obstacles' footprints for a top view: discs of cylinders and spheres, rectangles of boxes."""
    patches = []
    for row in range(len(obstacles)):
        c, lo, hi = obstacles.center[row], obstacles.lo[row], obstacles.hi[row]
        if int(obstacles.kind[row]) == BOX_KIND:
            patches.append(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1]))
        else:
            patches.append(Circle((c[0], c[1]), float(obstacles.radius[row])))
    return PatchCollection(patches, facecolor=to_rgba(OBSTACLE_COLOR, 0.45), edgecolor="0.35", linewidth=0.6,
                           zorder=0.5)


def _obstacle_label(obstacles: Any) -> str:
    counts = {name: int(np.count_nonzero(obstacles.kind == kind)) for kind, name in enumerate(OBSTACLE_KINDS)}
    parts = [f"{n} {name}{'s' if n > 1 else ''}" for name, n in counts.items() if n]
    return f"obstacles ({', '.join(parts)})"


def _marker_size(n: int) -> float:
    return float(np.clip(7.5 * (27 / max(n, 1)) ** 0.25, 4.0, 10.0))


def _trail(data: RunData, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every UAV's path over the last TRAIL_S seconds before step k, NaN-separated into one polyline."""
    start = int(np.searchsorted(data.times, data.times[k] - TRAIL_S))
    segment = data.positions[start:k + 1]  # (S, N, 3)
    if segment.shape[0] < 2:
        return np.array([np.nan]), np.array([np.nan]), np.array([np.nan])
    gap = np.full((1, segment.shape[1], 3), np.nan)
    line = np.concatenate([segment, gap]).transpose(1, 0, 2).reshape(-1, 3)
    return line[:, 0], line[:, 1], line[:, 2]


class Scene:
    """The artists of one 3-D snapshot, updatable in place (the animation reuses one Scene).

    ``artists`` are the scene's own artists in drawing order of creation (paths, markers, danger spheres), not
    the axes' decoration or the obstacles: what :meth:`draw` redraws over a saved background (the animation).
    """

    def __init__(self, ax: Any, data: RunData, limits: np.ndarray, label_size: float = 9, zoom: float = 1.0,
                 polygons: list[np.ndarray] | None = None) -> None:
        self.ax, self.data = ax, data
        self.r_p = data.swarm_param("attacker_radius")
        _setup_3d(ax, limits, label_size, zoom)
        if data.obstacles is not None:  # ``polygons``: obstacle_polygons(data.obstacles, limits), if made already
            _draw_obstacles(ax, obstacle_polygons(data.obstacles, limits) if polygons is None else polygons)
        before = set(ax.get_children())
        size = _marker_size(len(data.agent_ids))
        (self.trail,) = ax.plot([], [], [], color="0.45", lw=0.7, alpha=0.6)
        self.zone_lines = {z: ax.plot([], [], [], ls="", marker="o", ms=size, mfc=color, mec="black", mew=0.5,
                                      alpha=0.9)[0] for z, (_, color) in ZONE_STYLE.items()}
        (self.gone,) = ax.plot([], [], [], ls="", marker="*", ms=size * 1.1, color=GONE_COLOR, alpha=0.8)
        self.target_path = self.target_now = None
        if data.target_track is not None:  # a moving target: its path so far and where it is
            (self.target_path,) = ax.plot([], [], [], color=TARGET_PATH_COLOR, lw=1.4, alpha=0.9)
            (self.target_now,) = ax.plot([], [], [], ls="", marker="x", ms=12, mew=2.5, color=TARGET_COLOR)
        elif data.target is not None:
            ax.plot(*data.target[:, None], ls="", marker="x", ms=12, mew=2.5, color=TARGET_COLOR)
        self.attacker_lines = [ax.plot([], [], [], ls="", marker="s", ms=size * 1.3, mfc="none",
                                       mec=attacker_color(j), mew=2.0)[0] for j in range(data.attacker_count)]
        # one danger sphere per attacker, made once and moved by update (the polygons plot_surface would make)
        self._unit_sphere = _surface_quads(*_sphere(np.zeros(3), self.r_p))
        self.attacker_spheres: list[Any] = []
        for j in range(data.attacker_count):
            sphere = Poly3DCollection(self._unit_sphere, facecolors=to_rgba(attacker_color(j)), shade=False,
                                      alpha=0.10, linewidth=0, antialiased=False)
            sphere.set_visible(False)
            ax.add_collection3d(sphere, autolim=False)
            self.attacker_spheres.append(sphere)
        self.gone_info = data.gone
        self.artists = [child for child in ax.get_children() if child not in before]

    @property
    def attacker_line(self) -> Any:
        """The marker of attacker 0 (None without an attacker)."""
        return self.attacker_lines[0] if self.attacker_lines else None

    @property
    def spheres(self) -> list[Any]:
        """The danger spheres drawn at the current step (one per attacker present)."""
        return [sphere for sphere in self.attacker_spheres if sphere.get_visible()]

    def update(self, k: int) -> None:
        data = self.data
        self.trail.set_data_3d(*_trail(data, k))
        p, z = data.positions[k], data.zones[k]
        for zone, line in self.zone_lines.items():
            sel = (z == zone) & np.isfinite(p[:, 0])
            line.set_data_3d(p[sel, 0], p[sel, 1], p[sel, 2])
        gone = [pos for t, pos, _ in self.gone_info.values() if t < data.times[k]]
        g = np.array(gone).reshape(-1, 3)
        self.gone.set_data_3d(g[:, 0], g[:, 1], g[:, 2])
        if self.target_path is not None:
            past = data.target_track[:k + 1]
            past = past[np.isfinite(past[:, 0])]
            self.target_path.set_data_3d(past[:, 0], past[:, 1], past[:, 2])
            self.target_now.set_data_3d(*data.target_track[k][:, None])
        for j, (line, sphere) in enumerate(zip(self.attacker_lines, self.attacker_spheres, strict=True)):
            a = data.attackers[j, k]
            line.set_data_3d(*a[:, None])  # arrays: Line3D needs them when NaN
            present = bool(np.isfinite(a).all())
            sphere.set_visible(present)
            if present:
                sphere.set_verts(self._unit_sphere + a)

    def draw(self, renderer: Any) -> None:
        """Draw :attr:`artists` (set animated, left out of ``canvas.draw``) over the saved rest of the figure.

        In the order ``Axes3D.draw`` gives them: collections sorted by depth above the grid when the axes
        compute the z order (no obstacles), else by zorder (the obstacles' surfaces, static, lie below).
        """
        shown = [a for a in self.artists if a.get_visible()]
        collections = [a for a in shown if isinstance(a, Collection)]
        if self.ax.computed_zorder:
            offset = max(axis.get_zorder() for axis in (self.ax.xaxis, self.ax.yaxis, self.ax.zaxis)) + 1
            for rank, a in enumerate(sorted(collections, key=lambda a: a.do_3d_projection(), reverse=True)):
                a.zorder = offset + rank
        else:
            for a in collections:
                a.do_3d_projection()
        for a in sorted(shown, key=lambda a: a.zorder):
            a.draw(renderer)

    def title(self, k: int) -> str:
        return scene_title(self.data, k)


def scene_title(data: RunData, k: int) -> str:
    """The title of a scene at step ``k``: the time and the UAVs alive."""
    alive = int(np.isfinite(data.positions[k, :, 0]).sum())
    return f"t = {data.times[k]:.1f} s   ({alive}/{len(data.agent_ids)} UAVs)"


def _scene_legend(data: RunData, with_trail: bool = True) -> list[Any]:
    handles = [Line2D([], [], ls="", marker="o", ms=8, mfc=c, mec="black", mew=0.5, label=f"UAV, zone {lab}")
               for lab, c in ZONE_STYLE.values()]
    if data.target_track is not None:
        handles.append(Line2D([], [], ls="", marker="x", ms=9, mew=2.5, color=TARGET_COLOR,
                              label="target (food), now"))
        handles.append(Line2D([], [], color=TARGET_PATH_COLOR, lw=1.4, label="target path so far"))
    elif data.target is not None:
        handles.append(Line2D([], [], ls="", marker="x", ms=9, mew=2.5, color=TARGET_COLOR, label="target (food)"))
    if data.obstacles is not None:
        handles.append(Patch(facecolor=OBSTACLE_COLOR, alpha=0.45, edgecolor="0.35",
                             label=_obstacle_label(data.obstacles)))
    if data.attacker_count == 1:
        handles.append(Line2D([], [], ls="", marker="s", ms=9, mfc="none", mec=ATTACKER_COLOR, mew=2,
                              label="attacker"))
        handles.append(Patch(facecolor=ATTACKER_COLOR, alpha=0.2,
                             label=f"danger zone r_p = {data.swarm_param('attacker_radius'):g} m"))
    elif data.attacker_count > 1:
        handles += [Line2D([], [], ls="", marker="s", ms=9, mfc="none", mec=attacker_color(j), mew=2,
                           label=data.attacker_name(j)) for j in range(data.attacker_count)]
        handles.append(Patch(facecolor="0.5", alpha=0.2,
                             label=f"danger zones r_p = {data.swarm_param('attacker_radius'):g} m (attacker's colour)"))
    kinds = {kind for _, _, kind in data.gone.values()}
    if kinds:
        handles.append(Line2D([], [], ls="", marker="*", ms=10, color=GONE_COLOR,
                              label=" / ".join(sorted(kinds)) + " (last position)"))
    if with_trail:
        handles.append(Line2D([], [], color="0.55", lw=1, label=f"path, last {TRAIL_S:g} s"))
    return handles


def _run_label(data: RunData) -> str:
    s = data.summary
    parts = [data.scenario]
    if s.get("engine"):
        parts.append(f"{s['engine']} engine")
    if s.get("vehicle"):
        parts.append(f"{s['vehicle']} vehicles")
    parts.append(f"N = {s.get('n', len(data.agent_ids))}")
    if s.get("seed") is not None:
        parts.append(f"seed {s['seed']}")
    return ", ".join(parts)


# --------------------------------------------------------------------------------------------- figures


def plot_fault_runs(runs: dict[str, str | Path], path: str | Path, events: dict[str, list[float]] | None = None,
                    title: str = "") -> Path:
    """Fault studies (agents killed, a host cut off): alive agents and the fleet's distance to the target over
    simulated time, one line per run directory's ``metrics.csv``; ``events`` marks times (e.g. losses) per run."""
    fig = _figure(10, 3.6)
    ax_alive, ax_dist = fig.subplots(1, 2)
    for (label, run_dir), color in zip(runs.items(), colormaps["tab10"].colors, strict=False):
        with open(Path(run_dir) / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        t = _floats([r["t"] for r in rows])
        ax_alive.step(t, _floats([r["alive"] for r in rows]), where="post", label=label, color=color)
        ax_dist.plot(t, _floats([r["centroid_to_target"] for r in rows]), label=label, color=color)
        for when in (events or {}).get(label, []):
            ax_alive.axvline(when, color=color, linestyle=":", linewidth=0.8)
    ax_alive.set(xlabel="simulated time [s]", ylabel="alive agents", title="agents in the run")
    ax_dist.set(xlabel="simulated time [s]", ylabel="centroid to target [m]", title="distance to the target")
    ax_alive.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return Path(path)


def snapshot_steps(n_steps: int, count: int = SNAPSHOT_COUNT) -> np.ndarray:
    """Step indices of ``count`` instants evenly spaced from the first to the last step."""
    return np.unique(np.round(np.linspace(0, n_steps - 1, count)).astype(int))


SNAPSHOT_DPI = 90


def plot_snapshots(data: RunData, path: Path) -> Path:
    """``snapshots.png``: the fleet at the :func:`snapshot_steps`, one 3-D panel each, three panels a row.

    The panels are identical but for the scene (same limits, view and size), so one 3-D axes draws them all:
    its decorations (panes, grid, ticks, labels) are rendered once and stamped into each panel
    (:func:`_stamp_decorations`), then for each panel in turn the axes is moved there, its scene updated
    (:meth:`Scene.update`) and drawn; the figure's title and legend last, the order ``Figure.draw`` gives
    them over six axes.
    """
    steps = snapshot_steps(len(data.times))
    cols = 3  # a short run (fewer than 6 steps) keeps the page width: legend and title fit
    rows = math.ceil(len(steps) / cols)
    fig = _figure(5.0 * cols, 4.5 * rows + 1.0, dpi=SNAPSHOT_DPI)
    fig.subplots_adjust(left=0.0, right=0.98, top=0.93, bottom=0.08, wspace=0.0, hspace=0.1)
    grid = fig.add_gridspec(rows, cols)
    boxes, corners = _pixel_boxes(fig, [grid[i].get_position(fig) for i in range(len(steps))], SNAPSHOT_DPI)
    limits = _scene_limits(data)
    ax = fig.add_axes(boxes[0], projection="3d")
    _setup_3d(ax, limits, zoom=1.08)
    ax.set_title(scene_title(data, int(steps[0])), fontsize=11, pad=-6, alpha=0.0)  # placed, not drawn
    stamp = _stamp_decorations(fig, ax)
    title_y = float(ax.title.get_position()[1])  # where matplotlib put it: given from now on (no layout per panel)
    ax.title.set_alpha(None)
    scene = Scene(ax, data, limits, zoom=1.08, polygons=obstacle_polygons(data.obstacles, limits))
    title = fig.suptitle(f"Fleet at successive instants — {_run_label(data)}", fontsize=13)
    handles = _scene_legend(data)
    legend = fig.legend(handles=handles, loc="lower center", ncol=5 if len(handles) <= 10 else 6, fontsize=9,
                        frameon=False)
    on_top = sorted((title, legend), key=lambda artist: artist.get_zorder())
    for artist in (ax, *on_top):
        artist.set_visible(False)
    fig.canvas.draw()  # the figure's background
    renderer = fig.canvas.get_renderer()
    ax.set_visible(True)
    for box, (x0, y0), k in zip(boxes, corners, steps, strict=True):
        ax.set_position(box)
        if stamp is not None:
            stamp.x, stamp.y = stamp.x0 + x0 - corners[0][0], stamp.y0 + y0 - corners[0][1]
        scene.update(int(k))
        ax.set_title(scene.title(int(k)), fontsize=11, pad=-6, y=title_y)  # y given: no automatic placement
        ax.title.set_y(title_y)  # Axes3D.set_title scales y by 0.92
        ax.draw(renderer)
    for artist in on_top:
        artist.set_visible(True)
        artist.draw(renderer)
    _write_png(fig, path, SNAPSHOT_DPI)
    return path


class _Stamp(Artist):
    """Pixels composited at a fixed place of the canvas: decorations rendered once for identical axes.

    ``x0, y0``: where they were rendered (display pixels, from the bottom left); ``x, y``: where they are drawn.
    """

    def __init__(self, image: np.ndarray, x: int, y: int) -> None:
        super().__init__()
        self.image, self.x, self.y = image, x, y
        self.x0, self.y0 = x, y
        self.set_zorder(-math.inf)  # first in the axes: where Axes3D.draw puts panes, grid and axes

    def draw(self, renderer: Any) -> None:
        if self.get_visible():
            gc = renderer.new_gc()
            renderer.draw_image(gc, self.x, self.y, self.image)
            gc.restore()


def _pixel_boxes(fig: Figure, boxes: Sequence[Any],
                 dpi: float) -> tuple[list[tuple[float, ...]], list[tuple[int, int]]]:
    """``boxes`` (figure fractions) of one size, moved to whole pixels at ``dpi`` (by less than half a pixel):
    (the boxes as (x0, y0, width, height) fractions, their lower left corners in pixels).

    Axes of one size at whole-pixel offsets draw the same pixels shifted, so one rendering of their
    decorations can be copied into each exactly.
    """
    width, height = fig.get_figwidth() * dpi, fig.get_figheight() * dpi
    size = round(boxes[0].width * width), round(boxes[0].height * height)
    corners = [(round(box.x0 * width), round(box.y0 * height)) for box in boxes]
    fractions = [(x / width, y / height, size[0] / width, size[1] / height) for x, y in corners]
    return fractions, corners


def _stamp_decorations(fig: Figure, ax: Any) -> _Stamp | None:
    """Render the decorations of the 3-D axes ``ax`` (panes, grid, ticks, tick and axis labels) once and give
    them to it as a :class:`_Stamp`, drawn where ``Axes3D.draw`` draws them (after the background, before
    everything else); the axes draws them no more (axis off). ``ax`` must hold nothing but its decorations
    (a title of alpha 0 is placed, not drawn): the figure is drawn once with its own and the axes' background
    transparent, and the stamp is the drawn pixels. None if nothing was drawn.
    """
    backgrounds = (fig.patch, ax.patch)
    for patch in backgrounds:
        patch.set_visible(False)
    fig.canvas.draw()
    for patch in backgrounds:
        patch.set_visible(True)
    pixels = np.asarray(fig.canvas.buffer_rgba())  # (H, W, 4), top row first, transparent background
    rows, cols = np.nonzero(pixels[..., 3])
    ax.set_axis_off()  # the stamp draws them
    if not rows.size:
        return None
    top, bottom, left, right = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    image = pixels[top:bottom, left:right][::-1].copy()  # draw_image: bottom row first
    stamp = _Stamp(image, int(left), int(pixels.shape[0] - bottom))  # display pixels count up from the bottom
    ax.add_artist(stamp)
    return stamp


def plot_trajectories(data: RunData, path: Path) -> Path:
    fig = _figure(14.5, 6.6)
    limits = _scene_limits(data)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.2, 1.0))
    ax3 = fig.add_subplot(grid[0], projection="3d")
    _setup_3d(ax3, limits, 10, zoom=1.1)
    top = fig.add_subplot(grid[1])
    if data.obstacles is not None:
        _draw_obstacles(ax3, obstacle_polygons(data.obstacles, limits))
        top.add_collection(_obstacle_patches(data.obstacles), autolim=False)
    cmap = colormaps["viridis"]
    n = len(data.agent_ids)
    gone = data.gone
    # every UAV's path in one collection per view, then the start and end markers (one artist each)
    paths, colors = [], []
    ends: dict[bool, list[tuple[np.ndarray, Any]]] = {True: [], False: []}  # gone? -> (end, colour)
    for j in range(n):
        p = data.positions[:, j]
        ok = np.isfinite(p[:, 0])
        if not ok.any():
            continue
        paths.append(p[ok])
        colors.append(cmap(j / max(n - 1, 1)))
        ends[j in gone].append((p[ok][-1], colors[-1]))
    ax3.computed_zorder = False  # drawn in the order added (as lines are anyway): paths, markers, attackers
    if paths:
        ax3.add_collection3d(Line3DCollection(paths, colors=colors, linewidths=0.7, alpha=0.8, zorder=2),
                             autolim=False)
        top.add_collection(LineCollection([q[:, :2] for q in paths], colors=colors, linewidths=0.7, alpha=0.8,
                                          zorder=2), autolim=False)
        starts = np.array([q[0] for q in paths])
        ax3.plot(starts[:, 0], starts[:, 1], starts[:, 2], ls="", marker="o", ms=4, mfc="white", mec="0.3", mew=0.8)
        top.plot(starts[:, 0], starts[:, 1], ls="", marker="o", ms=4, mfc="white", mec="0.3", mew=0.8)
    if ends[False]:
        last = np.array([e for e, _ in ends[False]])
        fill = [c for _, c in ends[False]]
        ax3.scatter(last[:, 0], last[:, 1], last[:, 2], s=5 ** 2, c=fill, marker="o", edgecolors="black",
                    linewidths=0.5, depthshade=False, zorder=2)
        top.scatter(last[:, 0], last[:, 1], s=5 ** 2, c=fill, marker="o", edgecolors="black", linewidths=0.5,
                    zorder=2)
    if ends[True]:
        last = np.array([e for e, _ in ends[True]])
        ax3.plot(last[:, 0], last[:, 1], last[:, 2], ls="", marker="*", ms=11, color=GONE_COLOR)
        top.plot(last[:, 0], last[:, 1], ls="", marker="*", ms=11, color=GONE_COLOR)
    handles = [Line2D([], [], color=cmap(0.5), lw=1, label=f"UAV path ({n} UAVs, colour = id)"),
               Line2D([], [], ls="", marker="o", ms=5, mfc="white", mec="0.3", label="start"),
               Line2D([], [], ls="", marker="o", ms=5, mfc=cmap(0.5), mec="black", mew=0.5, label="end")]
    if gone:
        kinds = " / ".join(sorted({kind for _, _, kind in gone.values()}))
        handles.append(Line2D([], [], ls="", marker="*", ms=11, color=GONE_COLOR, label=f"{kinds} ({len(gone)})"))
    for j in range(data.attacker_count):
        a = data.attackers[j][np.isfinite(data.attackers[j, :, 0])]
        if not len(a):
            continue
        color = attacker_color(j)
        ax3.plot(a[:, 0], a[:, 1], a[:, 2], color=color, lw=1.8, ls="--")
        top.plot(a[:, 0], a[:, 1], color=color, lw=1.8, ls="--")
        for ax, sl in ((ax3, slice(0, 3)), (top, slice(0, 2))):
            ax.plot(*a[[0], sl].T, ls="", marker="s", ms=9, mfc="none", mec=color, mew=2)
            ax.plot(*a[[-1], sl].T, ls="", marker="s", ms=9, mfc=color, mec=color)
    if data.attacker_count == 1 and np.isfinite(data.attacker[:, 0]).any():
        handles += [Line2D([], [], color=ATTACKER_COLOR, lw=1.8, ls="--", label="attacker path"),
                    Line2D([], [], ls="", marker="s", ms=8, mfc="none", mec=ATTACKER_COLOR, mew=2,
                           label="attacker start"),
                    Line2D([], [], ls="", marker="s", ms=8, mfc=ATTACKER_COLOR, mec=ATTACKER_COLOR,
                           label="attacker end")]
    elif data.attacker_count > 1:
        handles += [Line2D([], [], color=attacker_color(j), lw=1.8, ls="--", label=f"{data.attacker_name(j)} path")
                    for j in range(data.attacker_count) if np.isfinite(data.attackers[j, :, 0]).any()]
        handles += [Line2D([], [], ls="", marker="s", ms=8, mfc="none", mec="0.3", mew=2, label="attacker start"),
                    Line2D([], [], ls="", marker="s", ms=8, mfc="0.3", mec="0.3", label="attacker end")]
    if data.target_track is not None:  # a moving target: its whole path, where it started and ended
        w = data.target_path
        ax3.plot(w[:, 0], w[:, 1], w[:, 2], color=TARGET_PATH_COLOR, lw=1.6)
        top.plot(w[:, 0], w[:, 1], color=TARGET_PATH_COLOR, lw=1.6)
        for ax, sl in ((ax3, slice(0, 3)), (top, slice(0, 2))):
            ax.plot(*w[[0], sl].T, ls="", marker="o", ms=7, mfc="none", mec=TARGET_PATH_COLOR, mew=2)
            ax.plot(*w[[-1], sl].T, ls="", marker="x", ms=13, mew=3, color=TARGET_COLOR)
        handles += [Line2D([], [], color=TARGET_PATH_COLOR, lw=1.6, label="target path"),
                    Line2D([], [], ls="", marker="o", ms=7, mfc="none", mec=TARGET_PATH_COLOR, mew=2,
                           label="target start"),
                    Line2D([], [], ls="", marker="x", ms=9, mew=2.5, color=TARGET_COLOR, label="target (food), end")]
    elif data.target is not None:
        ax3.plot(*data.target[:, None], ls="", marker="x", ms=13, mew=3, color=TARGET_COLOR)
        top.plot([data.target[0]], [data.target[1]], ls="", marker="x", ms=13, mew=3, color=TARGET_COLOR)
        handles.append(Line2D([], [], ls="", marker="x", ms=9, mew=2.5, color=TARGET_COLOR, label="target (food)"))
    if data.obstacles is not None:
        handles.append(Patch(facecolor=OBSTACLE_COLOR, alpha=0.45, edgecolor="0.35",
                             label=_obstacle_label(data.obstacles)))
    top.set_xlim(*limits[0])
    top.set_ylim(*limits[1])
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.grid(alpha=0.3)
    # the titles where matplotlib's automatic placement puts them (above axes whose ticks are not on top),
    # given: that placement lays out every tick of the axes once more
    top.set_title("top view (x–y)", y=1.0)
    ax3.set_title("3-D view", y=1.0)
    ax3.title.set_y(1.0)  # Axes3D.set_title scales y by 0.92
    t0, t1 = data.times[0], data.times[-1]
    fig.suptitle(f"Trajectories, t = {t0:.0f}–{t1:.1f} s — {_run_label(data)}", fontsize=13)
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=9, frameon=False)
    fig.subplots_adjust(left=0.0, right=0.97, top=0.9, bottom=0.15, wspace=0.08)
    _save(fig, path, dpi=90)
    return path


def _events(data: RunData, axes: Sequence[Any]) -> list[Any]:
    """Capture times (red dotted) and the reach time (green dashed) on every panel; returns legend handles."""
    handles = []
    capture_times = sorted(float(c["t"]) for c in data.summary.get("captures") or [] if c.get("t") is not None)
    if not capture_times:
        capture_times = sorted(t for t, _, kind in data.gone.values() if kind == "captured")
    reach = data.summary.get("reach_time_s")
    for ax in axes:
        for t in capture_times:
            ax.axvline(t, color=CAPTURE_COLOR, ls=":", lw=0.9, alpha=0.7)
        if reach is not None:
            ax.axvline(reach, color="#2ca02c", ls="--", lw=1.2)
    if capture_times:
        handles.append(Line2D([], [], color=CAPTURE_COLOR, ls=":", lw=1, label=f"capture ({len(capture_times)})"))
    if reach is not None:
        handles.append(Line2D([], [], color="#2ca02c", ls="--", lw=1.2, label=f"reached, {reach:.1f} s"))
    return handles


def _positive(values: np.ndarray) -> np.ndarray:
    return np.where(values > 0, values, np.nan)


def _log_axis(ax: Any, series: Sequence[np.ndarray | None]) -> None:
    """Log y with readable plain-number ticks (1-2-5 per decade when the data span few decades)."""
    ax.set_yscale("log")
    values = np.concatenate([_positive(s) for s in series if s is not None] or [np.array([np.nan])])
    values = values[np.isfinite(values)]
    decades = np.log10(values.max() / values.min()) if values.size else 0.0
    if decades <= 3.0:
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())


def _minor_ticks_as_one_line(ax: Any) -> None:
    """Draw the unlabelled minor y ticks of ``ax`` (a log axis: dozens) as one line of tick markers.

    Matplotlib makes each tick an object of three lines and two texts, which costs a log axis' minor ticks
    a sixth of ``timeseries.png``; the marks (the same marker, size, width and colour as a minor tick's, at
    the ticks matplotlib would draw: inside the view, not on a major tick) are the same pixels. Call it once
    the limits are final; left as it is if a minor tick has a label or a grid line.
    """
    axis = ax.yaxis
    locs = np.asarray(axis.get_minorticklocs(), dtype=float)
    proto = axis.get_minor_ticks(1)[0]
    if not locs.size or proto.gridline.get_visible() or proto.tick2line.get_visible() or any(
            axis.get_minor_formatter().format_ticks(list(locs))):
        return
    # the ticks Axis._update_ticks draws: within the view, in the axis' transformed coordinates (rtol 1e-10)
    low, high = axis.get_transform().transform(np.asarray(axis.get_view_interval(), dtype=float))
    low, high = min(low, high), max(low, high)
    at = axis.get_transform().transform(locs)
    slack = 1e-10 * (high - low)
    locs = locs[(at >= low - slack) & (at <= high + slack)]
    mark = proto.tick1line
    if mark.get_visible() and locs.size:
        ax.add_artist(Line2D(np.zeros(len(locs)), locs, transform=ax.get_yaxis_transform(which="tick1"),
                             linestyle="none", marker=mark.get_marker(), markersize=mark.get_markersize(),
                             markeredgewidth=mark.get_markeredgewidth(), color=mark.get_color(),
                             markeredgecolor=mark.get_markeredgecolor(), markerfacecolor=mark.get_markerfacecolor(),
                             zorder=axis.get_zorder(), clip_on=False))
    axis.set_minor_locator(NullLocator())


def _has(data: RunData, *names: str) -> bool:
    return all(name in data.metrics and np.isfinite(data.metrics[name]).any() for name in names)


def _indexed_columns(data: RunData, prefix: str, suffix: str = "") -> list[int]:
    """The ``j`` of the metrics columns ``<prefix><j><suffix>`` with a value (e.g. ``captured_by_<j>``), ascending."""
    found = []
    for name in data.metrics:
        if name.startswith(prefix) and name.endswith(suffix):
            index = name[len(prefix):len(name) - len(suffix)]
            if index.isdigit() and _has(data, name):
                found.append(int(index))
    return sorted(found)


def _attacker_msd_columns(data: RunData) -> dict[int, tuple[str, str]]:
    """Attacker j -> its (diffusion, non-cooperative) MSD columns, when the run has per-attacker ones.

    ``msd_attacker_<j>_diffusion`` / ``_noncooperative``; attacker 0 falls back to ``msd_attacker_diffusion``
    when it has no column of its own. {} for a run with the one-attacker columns only.
    """
    found = _indexed_columns(data, "msd_attacker_", "_diffusion")
    if not found:
        return {}
    columns = {j: (f"msd_attacker_{j}_diffusion", f"msd_attacker_{j}_noncooperative") for j in found}
    if 0 not in columns and _has(data, "msd_attacker_diffusion"):
        columns[0] = ("msd_attacker_diffusion", "msd_attacker_noncooperative")
    return dict(sorted(columns.items()))


def timeseries_panels(data: RunData) -> list[str]:
    """The panels of ``timeseries.png``, top to bottom: those of every run, then the ones its metrics fill."""
    panels = ["zones"]
    if data.attacker_count and _has(data, "alive"):
        panels.append("survivors")
    panels += ["separation", "msd_target"]
    if _has(data, "msd_attacker_diffusion") or _attacker_msd_columns(data):
        panels.append("msd_attacker")
    panels += ["speed", "distance"]
    if _has(data, "min_clearance"):  # SPEC §8.2 obstacles
        panels.append("clearance")
    if _has(data, "tracking_lag"):  # SPEC §8.1 moving target
        panels.append("tracking")
    if _has(data, "wind_x"):
        panels.append("wind")
    return panels


def plot_timeseries(data: RunData, path: Path) -> Path:
    m = data.metrics
    t = m["t"]
    panels = timeseries_panels(data)
    heights = {"zones": 1.25, "survivors": 0.8, "separation": 1.0, "msd_target": 1.0, "msd_attacker": 1.0, "speed": 0.8,
               "distance": 0.8, "clearance": 1.0, "tracking": 1.0, "wind": 1.0}
    fig = _figure(11, 1.95 * sum(heights[p] for p in panels) + 1.0)
    axes = fig.subplots(len(panels), 1, sharex=True, gridspec_kw={"height_ratios": [heights[p] for p in panels]})
    axes = np.atleast_1d(axes)
    event_handles = _events(data, axes)
    for ax, panel in zip(axes, panels, strict=True):
        ax.grid(alpha=0.3)
        if panel == "zones":
            counts = [np.nan_to_num(m.get(f"zone_{z}", np.zeros_like(t))) for z in ZONE_STYLE]
            ax.stackplot(t, *counts, colors=[c for _, c in ZONE_STYLE.values()], alpha=0.85,
                         labels=[lab for lab, _ in ZONE_STYLE.values()], step="post")
            ax.set_ylabel("UAVs per zone")
            ax.set_ylim(0, len(data.agent_ids) * 1.05)
            handles, labels = ax.get_legend_handles_labels()
            ax.legend(handles[::-1], labels[::-1], loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8,
                      title="zone", title_fontsize=8)
        elif panel == "survivors":  # UAVs alive, and the captures (per attacker when the run has them)
            ax.step(t, m["alive"], where="post", color=SURVIVOR_COLOR, lw=1.2, label="survivors (UAVs alive)")
            by_attacker = _indexed_columns(data, "captured_by_")
            for j in by_attacker:
                ax.step(t, m[f"captured_by_{j}"], where="post", color=attacker_color(j), lw=1.1,
                        label=f"captured by {data.attacker_name(j)}")
            if not by_attacker and _has(data, "captured_total"):
                ax.step(t, m["captured_total"], where="post", color=CAPTURE_COLOR, ls="--", lw=1.1,
                        label="captured (cumulative)")
            ax.set_ylim(0, max(len(data.agent_ids), float(np.nanmax(m["alive"]))) * 1.05)
            ax.set_ylabel("UAVs")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
        elif panel == "msd_attacker" and _attacker_msd_columns(data):  # one pair of lines per attacker
            columns = _attacker_msd_columns(data)
            handles = []
            for j, (diffusion, noncooperative) in columns.items():
                color = attacker_color(j)
                ax.plot(t, _positive(m[diffusion]), color=color, lw=1.1)
                if noncooperative in m:
                    ax.plot(t, _positive(m[noncooperative]), color=color, ls="--", lw=1.0)
                handles.append(Line2D([], [], color=color, lw=1.1, label=data.attacker_name(j)))
            handles += [Line2D([], [], color="0.3", lw=1.1, label="ATC diffusion"),
                        Line2D([], [], color="0.3", ls="--", lw=1.0, label="non-cooperative")]
            _log_axis(ax, [m.get(name) for pair in columns.values() for name in pair])
            ax.set_ylabel("attacker MSD (m²)")
            ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8,
                      title="attacker estimates", title_fontsize=8)
        elif panel == "separation":
            if "min_separation" in m:
                ax.plot(t, m["min_separation"], color="black", lw=1.2, label="minimum separation")
            if "median_neighbor_distance" in m:
                ax.plot(t, m["median_neighbor_distance"], color="#1f77b4", lw=1.0, alpha=0.8,
                        label="median link length")
            r_safe, r = data.swarm_param("separation_radius"), data.swarm_param("ideal_distance")
            ax.axhline(r_safe, color=CAPTURE_COLOR, ls="--", lw=1, label=f"r_safe = {r_safe:g} m")
            ax.axhline(r, color="#2ca02c", ls="-.", lw=1, label=f"r = {r:g} m")
            ax.set_ylim(bottom=0)
            ax.set_ylabel("separation (m)")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
        elif panel in ("msd_target", "msd_attacker"):
            what = panel.split("_")[1]
            for key, color, label in (("diffusion", "#1f77b4", "ATC diffusion"),
                                      ("noncooperative", "#ff7f0e", "non-cooperative")):
                name = f"msd_{what}_{key}"
                if name in m:
                    ax.plot(t, _positive(m[name]), color=color, lw=1.1, label=label)
            _log_axis(ax, [m.get(f"msd_{what}_{key}") for key in ("diffusion", "noncooperative")])
            ax.set_ylabel(f"{what} MSD (m²)")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, title=f"{what} estimate",
                      title_fontsize=8)
        elif panel == "speed":
            if "mean_speed" in m:
                ax.plot(t, m["mean_speed"], color="black", lw=1.1, label="mean UAV speed")
            v_max = data.swarm_param("v_max")
            ax.axhline(v_max, color="0.4", ls="--", lw=1, label=f"v_max = {v_max:g} m/s")
            ax.set_ylim(0, v_max * 1.1)
            ax.set_ylabel("speed (m/s)")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
        elif panel == "distance":
            if "centroid_to_target" in m:
                ax.plot(t, m["centroid_to_target"], color="#8c564b", lw=1.1, label="fleet centroid → target")
            ax.set_ylim(bottom=0)
            ax.set_ylabel("to target (m)")
            handles, _ = ax.get_legend_handles_labels()
            ax.legend(handles=handles + event_handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
        elif panel == "clearance":  # SPEC §8.2: min over the fleet and the obstacles of φ_o − r_b
            clearance = m["min_clearance"]
            ax.plot(t, clearance, color="black", lw=1.1, label="minimum clearance φ_o − r_b")
            ax.axhline(0.0, color=COLLISION_COLOR, ls="--", lw=1,
                       label=f"contact: φ_o = r_b = {data.body_radius:g} m")
            hits = np.nan_to_num(m.get("obstacle_collisions", np.zeros_like(t))) > 0
            if hits.any():
                count = int(np.nansum(m["obstacle_collisions"]))
                ax.plot(t[hits], clearance[hits], ls="", marker="x", ms=6, mew=1.5, color=COLLISION_COLOR,
                        label=f"collision ({count} UAV-step{'s' if count > 1 else ''})")
            low = float(np.nanmin(clearance))
            ax.set_ylim(bottom=min(-0.05 * float(np.nanmax(clearance)), 1.1 * low))
            ax.set_ylabel("clearance (m)")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
        elif panel == "tracking":  # SPEC §8.1: how far the estimates trail the moving target, and the fleet
            ax.plot(t, m["tracking_lag"], color=TARGET_PATH_COLOR, lw=1.1, label="tracking lag (> 0: behind)")
            ax.axhline(0.0, color="0.5", lw=0.8)
            ax.set_ylabel("lag (m)")
            distance = ax.twinx()
            if "centroid_to_target" in m:
                distance.plot(t, m["centroid_to_target"], color="#8c564b", ls="--", lw=1.0,
                              label="centroid → target (right)")
            distance.set_ylim(bottom=0)
            distance.set_ylabel("distance (m)", fontsize=8)
            distance.tick_params(labelsize=8)
            handles = ax.get_legend_handles_labels()[0] + distance.get_legend_handles_labels()[0]
            ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.06, 0.5), fontsize=8,
                      title="moving target", title_fontsize=8)
        elif panel == "wind":  # SPEC §8.4: the fleet's wind and how well the UAVs fly their commands in it
            for axis, color in zip("xyz", ("#d62728", "#2ca02c", "#1f77b4"), strict=True):
                ax.plot(t, m[f"wind_{axis}"], color=color, lw=1.0, label=f"wind {axis} (ENU)")
            ax.plot(t, np.sqrt(m["wind_x"] ** 2 + m["wind_y"] ** 2 + m["wind_z"] ** 2), color="#17becf", lw=1.4,
                    label="wind speed")
            if _has(data, "velocity_tracking_rms"):
                ax.plot(t, m["velocity_tracking_rms"], color="black", ls="--", lw=1.1,
                        label="velocity tracking RMS")
            ax.set_ylabel("wind (m/s)")
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
    top_margin = 0.55 / fig.get_figheight()
    axes[-1].set_xlabel("time t (s)")
    if len(t):
        end = max(float(t[-1]), float(data.summary.get("reach_time_s") or 0.0))
        axes[-1].set_xlim(t[0], end if end > t[0] else t[0] + 1)
    fig.suptitle(f"Metrics over time — {_run_label(data)}", fontsize=12, x=0.02, ha="left")
    fig.subplots_adjust(left=0.08, right=0.76, top=1 - top_margin, bottom=0.5 / fig.get_figheight(),
                        hspace=0.12)
    for ax in axes:
        if ax.get_yscale() == "log":
            _minor_ticks_as_one_line(ax)
    _draw_with_aligned_ylabels(fig, axes, dpi=100)
    _write_png(fig, path, 100)
    return path


def animation_frames(n_steps: int, max_frames: int = MAX_FRAMES) -> tuple[np.ndarray, int]:
    """The steps the GIF shows (at most ``max_frames``, evenly spaced) and its frame rate (about 12 s long)."""
    frames = np.unique(np.round(np.linspace(0, n_steps - 1, min(max_frames, n_steps))).astype(int))
    return frames, int(np.clip(round(len(frames) / 12), 4, 15))


def write_animation(data: RunData, path: str | Path, max_frames: int = MAX_FRAMES, dpi: int = 72) -> Path:
    """``flight.gif``: the whole flight in at most ``max_frames`` frames.

    Drawn by blitting: the static part of the figure (panes, grid, ticks, labels, legend, obstacles) is
    rendered once, and each frame redraws only the scene's artists (:meth:`Scene.draw`) and the title over a
    copy of it; the frames share one palette (from the first, middle and last frames) instead of one
    quantisation each. The file is written under a temporary name in the same directory and renamed, so a
    reader never sees half a GIF.
    """
    from PIL import Image  # noqa: PLC0415 (Pillow: only for the animation; pillow_available() checks)

    path = Path(path)
    frames, fps = animation_frames(len(data.times), max_frames)
    fig = _figure(6.4, 6.0, dpi=dpi)
    ax = fig.add_axes((0.0, 0.1, 1.0, 0.86), projection="3d")
    scene = Scene(ax, data, _scene_limits(data), label_size=8, zoom=1.12)
    # the title's two lines: the run (static, drawn once) and the time (redrawn), one line height apart
    fig.suptitle(_run_label(data), fontsize=9, y=0.99)
    below = offset_copy(fig.transFigure, fig=fig, y=-1.2 * 9, units="points")  # linespacing 1.2 x 9 pt
    title = fig.text(0.5, 0.99, "", fontsize=9, ha="center", va="top", transform=below)
    fig.legend(handles=_scene_legend(data, with_trail=False), loc="lower center", ncol=4, fontsize=7,
               frameon=False, columnspacing=1.0, handletextpad=0.3)
    for artist in [*scene.artists, title]:
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()  # everything but the animated artists
    background = canvas.copy_from_bbox(fig.bbox)
    renderer = canvas.get_renderer()

    def render(k: int) -> Image.Image:
        scene.update(k)
        title.set_text(scene.title(k))
        canvas.restore_region(background)
        scene.draw(renderer)
        title.draw(renderer)
        return Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0,
                                1).convert("RGB")  # a copy

    samples = [render(int(frames[i])) for i in sorted({0, len(frames) // 2, len(frames) - 1})]
    montage = Image.new("RGB", (samples[0].width, samples[0].height * len(samples)))
    for i, sample in enumerate(samples):
        montage.paste(sample, (0, i * sample.height))
    palette = montage.quantize(256, method=Image.Quantize.MEDIANCUT)
    images = [render(int(k)).quantize(palette=palette, dither=Image.Dither.NONE) for k in frames]
    temporary = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps),
                       loop=0)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


# --------------------------------------------------------------------------------------------- report


def _num(value: Any, fmt: str, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:{fmt}}{(' ' + unit) if unit else ''}"


def _msd_pair(block: Any) -> str:
    if not block:
        return "– (no attacker)"
    d, nc = block.get("diffusion"), block.get("noncooperative")
    text = f"{_num(d, '.3f')} / {_num(nc, '.3f')} m²"
    if d and nc:
        text += f" (diffusion = {d / nc:.2f} × non-coop)"
    return text


def _wind_text(wind: dict | None) -> str:
    """summary.json ``wind`` as one table cell."""
    if not wind:
        return "still air"
    mean = ", ".join(_num(v, ".2f") for v in wind["mean_m_s"])
    return f"({mean}) m/s, gusts σ {wind['gust_std_m_s']:g} m/s, turbulence σ {wind['turbulence_std_m_s']:g} m/s"


def _collisions_text(collisions: dict | None, data: RunData) -> str:
    """summary.json ``obstacle_collisions`` as one table cell."""
    where = f" with {_obstacle_label(data.obstacles)}" if data.obstacles is not None else ""
    if not collisions:
        return "–" + where
    count = int(collisions.get("count") or 0)
    if not count:
        return "0" + where
    agents = ", ".join(map(str, collisions.get("agents") or []))
    first = collisions.get("first_time_s")
    return (f"{count} UAV-step{'s' if count > 1 else ''} (agents {agents}"
            + (f", first at {first:.1f} s" if first is not None else "") + ")" + where)


def _obstacle_rows(data: RunData) -> list[tuple[str, Any]]:
    """Report rows of the obstacles (SPEC §8.2), none for a run without."""
    s = data.summary
    if s.get("obstacle_collisions") is None and data.obstacles is None:
        return []
    clearance = _num(s.get("min_clearance_m"), ".2f", "m")
    if clearance != "–":
        clearance += f" (φ_o − r_b, r_b = {data.body_radius:g} m)"
    return [("obstacle collisions", _collisions_text(s.get("obstacle_collisions"), data)),
            ("min clearance", clearance)]


def _target_motion_rows(data: RunData) -> list[tuple[str, Any]]:
    """Report rows of a moving target (SPEC §8.1), none for a static one."""
    motion = data.summary.get("target_motion")
    if not motion and data.target_track is None:
        return []
    motion = motion or {}
    kind = motion.get("kind") or (data.params.get("mission", {}).get("target_motion") or {}).get("kind", "moving")
    text = str(kind) + (f", estimator {motion['estimator']}" if motion.get("estimator") else "")
    lag = motion.get("tracking_lag_m")
    if lag is None and _has(data, "tracking_lag"):
        lag = float(np.nanmean(data.metrics["tracking_lag"]))
    distance = motion.get("mean_centroid_distance_m")
    tracking = _num(lag, ".2f", "m") + " (mean, > 0: estimates behind)"
    if distance is not None:
        tracking += f"; fleet centroid {_num(distance, '.1f', 'm')} from the target on average"
    return [("target motion", text), ("tracking lag", tracking)]


def _attackers_text(entries: Any) -> str | None:
    """summary.json ``attackers`` (a list of {name, tactic, speed_ratio, captures, ...}) as one table cell."""
    if not isinstance(entries, list) or not entries:
        return None
    parts = []
    for j, entry in enumerate(entries):
        entry = entry if isinstance(entry, dict) else {}
        details = [str(entry["tactic"])] if entry.get("tactic") else []
        if entry.get("speed_ratio") is not None:
            details.append(f"speed ratio {_num(entry['speed_ratio'], 'g')}")
        if entry.get("captures") is not None:
            count = int(entry["captures"])
            details.append(f"{count} capture{'' if count == 1 else 's'}")
        name = str(entry.get("name") or f"attacker {j}")
        parts.append(name + (f" ({', '.join(details)})" if details else ""))
    return "; ".join(parts)


def write_report(data: RunData, path: Path, images: Sequence[Path], pending: Sequence[Path] = ()) -> Path:
    """``report.md``: the summary as a table, then each of ``images`` (``pending``: still being rendered)."""
    s = data.summary
    msd = s.get("msd") or {}
    captured = s.get("captured") or []
    reached = s.get("reached")
    reach = (f"yes, at {s['reach_time_s']:.1f} s" if reached and s.get("reach_time_s") is not None
             else ("yes" if reached else ("no" if reached is not None else "–")))
    captures = ", ".join(f"{int(c['agent'])} at {float(c['t']):.1f} s" for c in s.get("captures") or [])
    target = "–" if data.target is None else "(" + ", ".join(f"{c:g}" for c in data.target) + ") m"
    attackers = _attackers_text(s.get("attackers"))
    rows = [
        ("scenario", data.scenario),
        ("engine", s.get("engine", "–")),
        ("UAVs N", s.get("n", len(data.agent_ids))),
        ("seed", s.get("seed", "–")),
        ("vehicle", s.get("vehicle", "–")),
        ("target", target),
        ("simulated time", _num(s.get("sim_time_s", float(data.times[-1])), ".1f", "s")),
        ("wall time", _num(s.get("wall_time_s"), ".2f", "s")),
        ("real-time factor", _num(s.get("real_time_factor"), ".1f", "×")),
        ("reached target", reach),
        *([("attackers", attackers)] if attackers else []),
        ("captured", f"{len(captured)}" + (f" ({captures})" if captures else "")),
        ("survivors", s.get("survivors", int(np.isfinite(data.positions[-1, :, 0]).sum()))),
        ("min separation", _num(s.get("min_separation_m"), ".2f", "m")),
        *_obstacle_rows(data),
        *_target_motion_rows(data),
        ("MSD target, diffusion / non-coop", _msd_pair(msd.get("target"))),
        ("MSD attacker, diffusion / non-coop", _msd_pair(msd.get("attacker"))),
        ("mean speed", _num(s.get("mean_speed_m_s"), ".2f", "m/s")),
        ("velocity tracking RMS", _num(s.get("velocity_tracking_rms_m_s"), ".3f", "m/s")),
        ("mean wind (ENU)", _wind_text(s.get("wind"))),
        ("rotor saturation", "–" if s.get("saturation_fraction") is None
         else f"{100 * s['saturation_fraction']:.2f} %"),
        ("lost agents", ", ".join(map(str, s.get("lost_agents") or [])) or "none"),
        ("interrupted", "yes" if s.get("interrupted") else "no"),
    ]
    lines = [f"# fishuav run report: {data.scenario}", "",
             f"Run directory: `{data.run_dir}` — {_run_label(data)}.", "",
             "| quantity | value |", "|---|---|"]
    lines += [f"| {k} | {str(v).replace('|', '/')} |" for k, v in rows]
    extras = (", grey = obstacles" if data.obstacles is not None else "") + (
        ", green line = the target's path" if data.target_track is not None else "")
    many = data.attacker_count > 1
    attacker_text = (", □ = attackers (one colour each) with their danger spheres r_p" if many
                     else ", □ = attacker with its danger sphere r_p" if data.attacker is not None else "")
    survivors = ", survivors and captures" + (" per attacker" if _indexed_columns(data, "captured_by_") else "")
    timeseries_extras = "".join(text for present, text in (
        (_has(data, "min_clearance"), ", the minimum clearance to the obstacles (collisions marked)"),
        (_has(data, "tracking_lag"), ", the tracking lag of the moving target")) if present)
    captions = {
        "snapshots.png": ("Snapshots", "The fleet at successive instants (circles = UAVs coloured by zone, "
                                       "× = target" + attacker_text + extras + "), as thesis Figs 5.3–5.22."),
        "trajectories_3d.png": ("Trajectories", "Every UAV's path, start and end, "
                                + ("the attackers' paths (one colour each)" if many else "the attacker's path")
                                + " and the target."),
        "timeseries.png": ("Metrics over time", "Zone counts"
                           + (survivors if "survivors" in timeseries_panels(data) else "")
                           + ", separation, estimation MSD (ATC diffusion vs non-cooperative, log scale), "
                             "speed, distance to the target" + timeseries_extras
                           + " and, with wind, the wind and the velocity tracking error."),
        "flight.gif": ("Animation", "The whole flight."),
    }
    pending_names = {Path(image).name for image in pending}
    for image in images:
        title, caption = captions.get(image.name, (image.stem, ""))
        if image.name in pending_names:
            caption += " (Rendered in the background after the run: the file appears when it is complete.)"
        link = Path(os.path.relpath(Path(image).resolve(), path.parent.resolve())).as_posix()
        lines += ["", f"## {title}", "", caption, "", f"![{title}]({link})"]
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------------------------- entry points


def pillow_available() -> bool:
    return importlib.util.find_spec("PIL") is not None


ANIMATION_MODES = ("wait", "background", "off")


def animation_mode(animation: bool | str) -> str:
    """``plot_run``'s ``animation``: True = "wait", False = "off", or one of :data:`ANIMATION_MODES`."""
    if animation is True or animation is False:
        return "wait" if animation else "off"
    if animation not in ANIMATION_MODES:
        raise ValueError(f"animation must be True, False or one of {', '.join(ANIMATION_MODES)}, got {animation!r}")
    return str(animation)


def start_animation(run_dir: str | Path, out_dir: str | Path | None = None) -> subprocess.Popen:
    """Render ``flight.gif`` of ``run_dir`` in a detached process; the process (``.wait()`` to wait for it).

    ``python -m fishuav_swarm.plot RUN_DIR --out OUT --only-animation`` in a new session (no terminal
    signals), with no inherited standard streams (a caller reading this process's output is not kept
    waiting). The GIF is written under a temporary name and renamed, so ``OUT/flight.gif`` appears
    complete; if the render fails, ``OUT/flight.gif.error`` says why.
    """
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    command = [sys.executable, "-m", "fishuav_swarm.plot", str(Path(run_dir).resolve()), "--out",
               str(out.resolve()), "--only-animation"]
    return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


PROCESSES_VARIABLE = "FISHUAV_PLOT_PROCESSES"  # 1: draw every figure in this process
CHILD_TIMEOUT_S = 120.0  # a second process that has not drawn its figure by then is ended, the figure drawn here


def figure_processes() -> int:
    """How many processes draw the figures: 2 when this process may use two CPUs and can fork (Linux, macOS),
    unless ``$FISHUAV_PLOT_PROCESSES`` is 1; else 1."""
    if os.environ.get(PROCESSES_VARIABLE, "").strip() == "1" or not hasattr(os, "fork"):
        return 1
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 2 if cpus >= 2 else 1


class _ForkedFigure:
    """One figure drawn by a forked copy of this process (the data are shared, copy-on-write, not sent).

    The child draws, writes the PNG and leaves by ``os._exit`` (no ``atexit``, no flushing of the parent's
    buffers); an exception is written to a pipe for :meth:`wait`. The child touches only numpy, matplotlib's Agg
    canvas and zlib, and a child that does not finish in time is killed, so a lock another thread of the
    parent held at the fork (a ROS graph's) costs at worst the figure's time once more, drawn in the parent.
    """

    def __init__(self, draw: Any, data: RunData, path: Path) -> None:
        self.draw, self.data, self.path = draw, data, path
        for stream in (sys.stdout, sys.stderr):  # nothing buffered twice
            stream.flush()
        self.reader, writer = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:  # the child
            code = 1
            try:
                os.close(self.reader)
                draw(data, path)
                code = 0
            except BaseException as exc:  # noqa: BLE001 (reported to the parent, which draws the figure itself)
                with contextlib.suppress(OSError):
                    os.write(writer, f"{type(exc).__name__}: {exc}".encode(errors="replace")[:4000])
            finally:
                os._exit(code)
        os.close(writer)

    def wait(self, timeout: float = CHILD_TIMEOUT_S) -> str | None:
        """Wait for the child: None if it wrote its figure, else why not (it is then ended)."""
        try:
            ready, _, _ = select.select([self.reader], [], [], timeout)  # an error message, or EOF at its exit
            message = os.read(self.reader, 4096).decode(errors="replace") if ready else "timed out"
        finally:
            os.close(self.reader)
        if not ready:
            self.kill()
            return message
        try:
            _, status = os.waitpid(self.pid, 0)
        except ChildProcessError:  # reaped elsewhere (SIGCHLD ignored): its message and its file tell
            return message or (None if self.path.is_file() else "no exit status")
        code = os.waitstatus_to_exitcode(status)
        return None if code == 0 and not message else (message or f"exit status {code}")

    def kill(self) -> None:
        """End the child (if still running) and reap it."""
        with contextlib.suppress(OSError):
            os.kill(self.pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self.pid, 0)


def write_figures(data: RunData, out: Path, processes: int | None = None, log: Any = None) -> list[Path]:
    """``snapshots.png``, ``trajectories_3d.png`` and ``timeseries.png`` of ``data`` in ``out``; their paths.

    With 2 ``processes`` (default :func:`figure_processes`) a forked child draws ``timeseries.png`` while this
    process draws the two 3-D figures (about the same time each); if the child fails, this process draws
    its figure after all (``log`` says why). The figures are the same either way.
    """
    processes = figure_processes() if processes is None else processes
    paths = {name: out / name for name in FIGURE_NAMES}
    child = None
    if processes > 1:
        try:
            child = _ForkedFigure(plot_timeseries, data, paths["timeseries.png"])
        except OSError as exc:  # no fork (resources): one process
            if log:
                log(f"figures drawn in one process ({exc})")
    try:
        plot_snapshots(data, paths["snapshots.png"])
        plot_trajectories(data, paths["trajectories_3d.png"])
        problem = child.wait() if child is not None else "one process"
    except BaseException:
        if child is not None:
            child.kill()
        raise
    if problem is not None:
        if child is not None and log:
            log(f"timeseries.png: the second process did not draw it ({problem}); drawn here")
        plot_timeseries(data, paths["timeseries.png"])
    return list(paths.values())


def plot_run(run_dir: str | Path, out_dir: str | Path | None = None, animation: bool | str = True,
             log: Any = None, tables: CsvTables | None = None) -> list[Path]:
    """Write the figures, report (and GIF) of ``run_dir`` to ``out_dir`` (default ``run_dir/figures``).

    ``animation``: True or "wait" renders ``flight.gif`` here; "background" starts :func:`start_animation`
    once the figures and the report (which links the GIF) are written, logs its pid and returns (the GIF
    is among the returned paths but appears when the process is done; a GIF of an earlier plot is removed
    first); False or "off": no GIF. Returns the written paths (report last). Raises :class:`NotARunError`
    if ``run_dir`` is not a run. ``log(message)`` receives progress and skip messages (default: stderr).
    ``tables``: the run's CSVs already parsed (see :func:`load_run`).
    """
    mode = animation_mode(animation)
    log = log or (lambda message: print(message, file=sys.stderr))
    data = load_run(run_dir, tables)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written = write_figures(data, out, log=log)
    gif = out / "flight.gif"
    if mode != "off" and not pillow_available():
        log("Pillow is not importable: flight.gif skipped (pip install pillow)")
        mode = "off"
    if mode == "wait":
        written.append(write_animation(data, gif))
    elif mode == "background":
        gif.unlink(missing_ok=True)  # of an earlier plot: what appears is this run's
        written.append(gif)
    written.append(write_report(data, out / "report.md", written, pending=[gif] if mode == "background" else ()))
    if mode == "background":
        process = start_animation(run_dir, out)
        log(f"flight.gif is being rendered in the background (pid {process.pid}): {gif}")
    return written


def render_animation(run_dir: str | Path, out_dir: str | Path | None = None) -> Path:
    """``flight.gif`` alone (what :func:`start_animation` runs); a failure is also written to ``flight.gif.error``."""
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    error = out / "flight.gif.error"
    error.unlink(missing_ok=True)
    try:
        return write_animation(load_run(run_dir), out / "flight.gif")
    except Exception as exc:
        error.write_text(f"flight.gif of {run_dir} was not written: {type(exc).__name__}: {exc}\n")
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m fishuav_swarm.plot",
        description="Plot a run directory of python -m fishuav_swarm.run: snapshots.png (thesis Figs 5.3-5.22 "
                    "style), trajectories_3d.png, timeseries.png, flight.gif and report.md.")
    parser.add_argument("run_dir", type=Path, help="run directory (trajectories.csv, metrics.csv, summary.json)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default RUN_DIR/figures)")
    parser.add_argument("--animation", choices=ANIMATION_MODES, default="wait",
                        help="flight.gif: render it before exiting (wait), in a detached process that writes it "
                             "when done (background), or not at all (off)")
    parser.add_argument("--no-animation", action="store_true", help="skip flight.gif (as --animation off)")
    parser.add_argument("--only-animation", action="store_true",
                        help="write flight.gif only (what the background render of --animation background runs)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    start = time.perf_counter()
    try:
        if args.only_animation:
            written = [render_animation(args.run_dir, args.out)]
        else:
            written = plot_run(args.run_dir, args.out, animation="off" if args.no_animation else args.animation)
    except NotARunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    print(f"plotted in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
