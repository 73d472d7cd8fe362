"""The swarm scene as a ``visualization_msgs/MarkerArray`` for RViz / Foxglove (pure builder).

One call of :func:`scene_markers` draws one instant of the mission in ``world`` (ENU, z up):

================================  ==========  ============================================================
namespace / id                    type        what
================================  ==========  ============================================================
``uav`` / agent id ``k``          SPHERE      UAV ``k``, :data:`UAV_DIAMETER` wide, coloured by its zone
                                              (:data:`ZONE_COLORS`)
``attacker`` / ``3 j``            CUBE        attacker ``j`` (0..K-1), :data:`ATTACKER_SIZE` wide, in its colour
                                              ``ATTACKER_COLORS[j]`` (attacker 0: purple)
``attacker`` / ``3 j + 1``        SPHERE      its translucent danger sphere of radius r_p (Zone IV inside;
                                              attacker 0: red :data:`DANGER_COLOR`, others: their colour)
``attacker`` / ``3 j + 2``        SPHERE      its translucent sphere of radius 2 r_p (Zone I outside;
                                              attacker 0: orange :data:`WARNING_COLOR`, others: their colour)
``target`` / 0                    LINE_LIST   a green × (two horizontal strokes) at the target
``edges`` / 0                     LINE_LIST   the communication graph, 2 points per edge
``food_estimates`` / 0            POINTS      every UAV's estimate w^f of the target (blue)
``attacker_estimates`` / ``j``    POINTS      every UAV's estimate w^p of attacker ``j``
                                              (``ATTACKER_ESTIMATE_COLORS[j]``; attacker 0: magenta)
``wind`` / 0                      ARROW       the fleet's wind (SPEC §8.4), from :data:`WIND_ARROW_LIFT` above
                                              the fleet's centroid, :data:`WIND_ARROW_SCALE` m per m/s (cyan;
                                              only in a run with wind)
``obstacles`` / row ``o``         CYLINDER    obstacle ``o`` (SPEC §8.2), translucent grey
                                  SPHERE      (:data:`OBSTACLE_COLOR`), its real size: a vertical cylinder
                                  CUBE        (scale = diameter, diameter, z_max − z_min; pose at the axis
                                              middle), a sphere (scale = diameter), a box (pose = centre,
                                              scale = max − min); only when ``obstacles`` are given
``target_path`` / 0               LINE_STRIP  the moving target's past positions (SPEC §8.1), thin green
                                              (:data:`TARGET_PATH_COLOR`); only when a path of ≥ 2 points is
                                              given (or accumulated by ``SceneMarkers(track_target=True)``)
================================  ==========  ============================================================

There are K >= 0 attackers: ``attacker_position`` is None (none), (3,) (one) or (K, 3) (row ``j`` =
attacker ``j``), the attacker estimates None, (N, 3) (of one attacker) or (N, K, 3) (UAV row, attacker);
a (1, 3) attacker and (N, 1, 3) estimates draw exactly what (3,) and (N, 3) do. Attacker ``j``'s colours
are entry ``j % len(ATTACKER_COLORS)`` of the palettes (:func:`attacker_colors`); entry 0 is the
one-attacker scene's, the others are Okabe–Ito hues (colour-blind safe).

Obstacles are duck-typed (attributes ``kind`` (O,) 0 sphere / 1 cylinder / 2 box, ``center`` (O, 3),
``radius`` (O,), ``lo`` / ``hi`` (O, 3), as ``fishuav_swarm.core.obstacles.Obstacles`` or
:class:`ObstacleShapes`), so this package needs nothing from fishuav_swarm.

Every marker is stamped with the simulated time, in ``frame_id`` (``world``), lifetime 0 (it persists
until replaced or deleted) and ``frame_locked`` false. Ids are stable (a UAV keeps ``("uav", k)`` for
its whole life), so a viewer updates markers in place. The builder is pure: the caller passes the keys
it showed last time (``previous_ids``) and gets DELETE markers for those not drawn any more (a UAV that
vanished, an attacker (its three keys) or estimates no longer given); :func:`shown_ids` reads the keys a MarkerArray
leaves on screen, and :class:`SceneMarkers` is the few lines of state that chain the two (and, with
``track_target=True``, collects the target's path: a point whenever the target has moved
:data:`TARGET_PATH_SPACING` from the last one, at most :data:`TARGET_PATH_MAX_POINTS`, oldest dropped).

RViz sizes a SPHERE / CUBE by its diameter / edge (``scale``), a CYLINDER (along its z axis) by
diameters and height, a LINE_LIST / LINE_STRIP by its line width (``scale.x``) and POINTS by point width
and height (``scale.x``, ``scale.y``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections import deque
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from fishuav_msgs_py.codecs import stamp_from_seconds
from fishuav_msgs_py.names import MARKERS, WORLD_FRAME

MARKERS_TOPIC = MARKERS

RGBA = tuple[float, float, float, float]
MarkerKey = tuple[str, int]  # (namespace, id): what RViz / Foxglove identify a marker by

# zone (fishuav_swarm.core.zones.ZONE_I..ZONE_IV) -> RGBA of the UAV sphere
ZONE_COLORS: dict[int, RGBA] = {
    1: (0.10, 0.75, 0.10, 1.0),  # I, attacker far (rho > 2 r_p): forage, green
    2: (1.00, 0.85, 0.00, 1.0),  # II, attacker approaching (r_p <= rho <= 2 r_p): hold, yellow
    3: (1.00, 0.50, 0.00, 1.0),  # III, attacker receding (r_p <= rho <= 2 r_p): recede, orange
    4: (0.90, 0.05, 0.05, 1.0),  # IV, attacker within r_p: flee, red
}
ATTACKER_COLOR: RGBA = (0.48, 0.17, 0.75, 1.0)  # purple cube
DANGER_COLOR: RGBA = (0.90, 0.05, 0.05, 0.20)  # sphere of radius r_p (translucent red)
WARNING_COLOR: RGBA = (1.00, 0.50, 0.00, 0.10)  # sphere of radius 2 r_p (translucent orange)
DANGER_ALPHA = 0.20  # of attacker j >= 1's r_p sphere (its own colour), as DANGER_COLOR's
WARNING_ALPHA = 0.10  # of attacker j >= 1's 2 r_p sphere, as WARNING_COLOR's
TARGET_COLOR: RGBA = (0.00, 0.60, 0.00, 1.0)  # the green x
EDGE_COLOR: RGBA = (0.50, 0.50, 0.50, 0.60)
FOOD_ESTIMATE_COLOR: RGBA = (0.10, 0.30, 1.00, 1.0)  # blue
ATTACKER_ESTIMATE_COLOR: RGBA = (1.00, 0.00, 1.00, 1.0)  # magenta
# attacker j -> colour of its cube (j modulo the length): entry 0 the one-attacker purple, then Okabe-Ito hues
# (distinct for the common colour-vision deficiencies; not the zone colours' yellow / orange, nor plain blue,
# which deuteranopes confuse with the purple)
ATTACKER_COLORS: tuple[RGBA, ...] = (
    ATTACKER_COLOR,
    (0.835, 0.369, 0.000, 1.0),  # vermillion #D55E00
    (0.000, 0.620, 0.451, 1.0),  # bluish green #009E73
    (0.337, 0.706, 0.914, 1.0),  # sky blue #56B4E9
    (0.800, 0.475, 0.655, 1.0),  # reddish purple #CC79A7
    (0.941, 0.894, 0.259, 1.0),  # yellow #F0E442
)
# attacker j -> colour of the UAVs' estimates of it: entry 0 the one-attacker magenta, then the attacker's colour
ATTACKER_ESTIMATE_COLORS: tuple[RGBA, ...] = (ATTACKER_ESTIMATE_COLOR, *ATTACKER_COLORS[1:])
WIND_COLOR: RGBA = (0.00, 0.80, 0.90, 1.0)  # cyan arrow
OBSTACLE_COLOR: RGBA = (0.55, 0.55, 0.55, 0.35)  # translucent grey
TARGET_PATH_COLOR: RGBA = (0.00, 0.70, 0.00, 0.8)  # green line

UAV_DIAMETER = 0.6  # m
ATTACKER_SIZE = 1.0  # m, cube edge
TARGET_ARM = 3.0  # m, length of each stroke of the x
TARGET_LINE_WIDTH = 0.25  # m
EDGE_LINE_WIDTH = 0.05  # m
ESTIMATE_POINT_SIZE = 0.3  # m
WIND_ARROW_SCALE = 2.0  # m of arrow per m/s of wind
WIND_ARROW_LIFT = 8.0  # m above the fleet's centroid
WIND_ARROW_SHAFT = 0.4  # m, shaft diameter (head: 2x wide, 3x long)
TARGET_PATH_WIDTH = 0.12  # m
TARGET_PATH_SPACING = 0.5  # m the target moves before SceneMarkers(track_target=True) keeps another point
TARGET_PATH_MAX_POINTS = 4000  # points kept of the tracked path (the oldest go first)

NS_UAV = "uav"
NS_ATTACKER = "attacker"
NS_TARGET = "target"
NS_EDGES = "edges"
NS_FOOD_ESTIMATES = "food_estimates"
NS_ATTACKER_ESTIMATES = "attacker_estimates"
NS_WIND = "wind"
NS_OBSTACLES = "obstacles"
NS_TARGET_PATH = "target_path"
OBSTACLE_SPHERE, OBSTACLE_CYLINDER, OBSTACLE_BOX = 0, 1, 2  # the kinds of SPEC §8.2 (fishuav_swarm.core.obstacles)
ATTACKER_BODY_ID = 0
ATTACKER_DANGER_ID = 1  # radius r_p
ATTACKER_WARNING_ID = 2  # radius 2 r_p
ATTACKER_ID_STRIDE = 3  # attacker j's markers are ATTACKER_ID_STRIDE * j + the ids above; its estimates' id is j
SINGLE_ID = 0  # id of the one marker in the target, edges and food estimate namespaces

_INT32_MAX = 2**31 - 1
_MARKER_TYPE = {OBSTACLE_SPHERE: Marker.SPHERE, OBSTACLE_CYLINDER: Marker.CYLINDER, OBSTACLE_BOX: Marker.CUBE}


class AttackerColors(NamedTuple):
    """The colours attacker ``j`` is drawn in (:func:`attacker_colors`)."""

    body: RGBA  # its cube
    danger: RGBA  # its translucent sphere of radius r_p
    warning: RGBA  # its translucent sphere of radius 2 r_p
    estimate: RGBA  # the UAVs' estimates of it


def attacker_colors(j: int) -> AttackerColors:
    """The colours of attacker ``j`` (>= 0): attacker 0 those of the one-attacker scene, then the palette's.

    Palette entry ``j % len(ATTACKER_COLORS)``; the danger / warning spheres of an entry other than 0 are
    its colour at :data:`DANGER_ALPHA` / :data:`WARNING_ALPHA`.
    """
    if isinstance(j, bool) or not isinstance(j, numbers.Integral) or j < 0:
        raise ValueError(f"attacker index must be a non-negative integer, got {j!r}")
    entry = int(j) % len(ATTACKER_COLORS)
    if entry == 0:
        return AttackerColors(ATTACKER_COLOR, DANGER_COLOR, WARNING_COLOR, ATTACKER_ESTIMATE_COLOR)
    r, g, b, _ = ATTACKER_COLORS[entry]
    return AttackerColors(ATTACKER_COLORS[entry], (r, g, b, DANGER_ALPHA), (r, g, b, WARNING_ALPHA),
                          ATTACKER_ESTIMATE_COLORS[entry])


def attacker_marker_ids(j: int) -> tuple[int, int, int]:
    """The ``attacker`` namespace ids of attacker ``j``'s body, danger sphere and warning sphere."""
    base = ATTACKER_ID_STRIDE * int(j)
    return base + ATTACKER_BODY_ID, base + ATTACKER_DANGER_ID, base + ATTACKER_WARNING_ID


class ObstacleShapes(NamedTuple):
    """Obstacles as plain arrays (what :func:`scene` makes of any object with these attributes).

    ``kind`` (O,) :data:`OBSTACLE_SPHERE` | :data:`OBSTACLE_CYLINDER` | :data:`OBSTACLE_BOX`; ``center``
    (O, 3) sphere centre / cylinder axis point / box midpoint; ``radius`` (O,) (0 for a box); ``lo`` / ``hi``
    (O, 3) axis-aligned bounds (a cylinder's z range is ``lo[:, 2]`` .. ``hi[:, 2]``, a box's min / max).
    """

    kind: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def poses_and_sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """(O, 3) centre and (O, 3) extent of every shape, as a marker draws it (diameters / edges / height)."""
        centers = self.center.copy()
        sizes = self.hi - self.lo
        cylinder = self.kind == OBSTACLE_CYLINDER
        centers[cylinder, 2] = 0.5 * (self.lo[cylinder, 2] + self.hi[cylinder, 2])
        sizes[cylinder, :2] = 2.0 * self.radius[cylinder, None]
        sphere = self.kind == OBSTACLE_SPHERE
        sizes[sphere] = 2.0 * self.radius[sphere, None]
        box = self.kind == OBSTACLE_BOX
        centers[box] = 0.5 * (self.lo[box] + self.hi[box])
        return centers, sizes


@dataclasses.dataclass(frozen=True)
class Scene:
    """One validated instant of the scene (what :func:`scene` returns); arrays are float64 / int64 copies."""

    stamp_s: float
    uav_ids: tuple[int, ...]
    uav_positions: np.ndarray  # (N, 3) m, world
    zones: np.ndarray  # (N,) 1..4
    target: np.ndarray  # (3,) m
    attacker_positions: np.ndarray  # (K, 3) m, row j = attacker j; (0, 3) without an attacker
    attacker_radius: float  # r_p, m (nan without an attacker)
    edges: np.ndarray  # (E, 2) row indices into uav_positions
    food_estimates: np.ndarray | None  # (N, 3), non-finite rows = no estimate
    attacker_estimates: np.ndarray | None  # (N, K', 3) [UAV row, attacker j], non-finite entries = no estimate
    wind: np.ndarray | None = None  # (3,) m/s, world ENU; None in still air
    obstacles: ObstacleShapes | None = None  # None: no obstacles (an empty set is None too)
    target_path: np.ndarray | None = None  # (P >= 2, 3) m, past target positions; None: not drawn

    @property
    def attacker_position(self) -> np.ndarray | None:
        """(3,) m, attacker 0 (the one of a one-attacker scene); None without an attacker."""
        return self.attacker_positions[0] if len(self.attacker_positions) else None


def scene(stamp_s: float, uav_ids: Sequence[int], uav_positions: np.ndarray, zones: np.ndarray,
          target: np.ndarray, attacker_position: np.ndarray | None, attacker_radius: float,
          edges: Iterable[tuple[int, int]], food_estimates: np.ndarray | None = None,
          attacker_estimates: np.ndarray | None = None, wind: np.ndarray | None = None, *,
          obstacles: Any = None, target_path: np.ndarray | None = None) -> Scene:
    """Check and normalise the inputs of :func:`scene_markers` (shared with the Foxglove view).

    Raises ValueError on a shape mismatch, a non-finite position / target / attacker / obstacle / path
    point, a duplicate or negative agent id, a zone outside 1..4, an edge row outside 0..N-1, a
    non-positive r_p (with an attacker), an unknown obstacle kind or an obstacle of no size. Non-finite
    estimate rows are allowed: that UAV has no estimate yet and is not drawn. A target path of fewer
    than 2 points is no path (None).

    ``attacker_position`` None, (3,) or (K, 3) becomes :attr:`Scene.attacker_positions` (0, 3), (1, 3) or
    (K, 3); ``attacker_estimates`` (N, 3) or (N, K', 3) becomes (N, 1, 3) or (N, K', 3). K' need not be K:
    estimates are drawn whether or not their attacker is (as with one attacker).
    """
    stamp_s = float(stamp_s)
    if not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise ValueError(f"stamp must be finite and non-negative, got {stamp_s!r}")
    if isinstance(uav_ids, np.ndarray) and uav_ids.ndim == 1 and uav_ids.dtype.kind in "iu":
        # an integer array (a fleet's ids): the same checks, on the array (per id, isinstance costs ~4 ms at N = 1000)
        out_of_range = (uav_ids < 0) | (uav_ids > _INT32_MAX)
        if out_of_range.any():
            k = uav_ids[int(np.argmax(out_of_range))]
            raise ValueError(f"agent id must be an integer in 0..{_INT32_MAX}, got {k!r}")
        ids = tuple(uav_ids.tolist())
    else:
        ids = tuple(uav_ids)
        for k in ids:
            if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 0 <= k <= _INT32_MAX:
                raise ValueError(f"agent id must be an integer in 0..{_INT32_MAX}, got {k!r}")
        ids = tuple(int(k) for k in ids)
    if len(set(ids)) != len(ids):
        raise ValueError(f"agent ids must be unique, got {list(ids)}")
    n = len(ids)
    positions = _finite_array(uav_positions, (n, 3), "uav_positions")
    zone = np.asarray(zones)
    if zone.shape != (n,) or not zones_valid(zone):
        raise ValueError(f"zones must be ({n},) with values in 1..4, got {zone!r}")
    target_arr = _finite_array(target, (3,), "target")
    attacker_arr = _attackers(attacker_position)
    radius = math.nan
    if len(attacker_arr):
        radius = float(attacker_radius)
        if not math.isfinite(radius) or radius <= 0.0:
            raise ValueError(f"attacker_radius must be finite and positive, got {attacker_radius!r}")
    edge_arr = np.array([] if edges is None else list(edges), dtype=np.int64)
    if edge_arr.size == 0:
        edge_arr = np.zeros((0, 2), dtype=np.int64)
    if edge_arr.ndim != 2 or edge_arr.shape[1] != 2 or (edge_arr.size and (edge_arr.min() < 0 or edge_arr.max() >= n)):
        raise ValueError(f"edges must be pairs of rows in 0..{n - 1}, got {edge_arr.tolist()}")
    return Scene(stamp_s=stamp_s, uav_ids=ids, uav_positions=positions, zones=zone.astype(np.int64),
                 target=target_arr, attacker_positions=attacker_arr, attacker_radius=radius, edges=edge_arr,
                 food_estimates=_estimates(food_estimates, n, "food_estimates"),
                 attacker_estimates=_attacker_estimates(attacker_estimates, n),
                 wind=None if wind is None else _finite_array(wind, (3,), "wind"),
                 obstacles=obstacle_shapes(obstacles), target_path=_path(target_path))


_ZONE_RANGE = (min(ZONE_COLORS), max(ZONE_COLORS))
assert set(ZONE_COLORS) == set(range(_ZONE_RANGE[0], _ZONE_RANGE[1] + 1))  # zones_valid's range test needs it


def zones_valid(zone: np.ndarray) -> bool:
    """Whether every entry of ``zone`` is a zone of :data:`ZONE_COLORS` (:func:`zones_valid_oracle`); an integer
    array by its range (the zones are 1..4), anything else as the oracle."""
    if zone.dtype.kind not in "iu":
        return zones_valid_oracle(zone)
    return not zone.size or bool(zone.min() >= _ZONE_RANGE[0] and zone.max() <= _ZONE_RANGE[1])


def zones_valid_oracle(zone: np.ndarray) -> bool:
    """``np.all(np.isin(zone, list(ZONE_COLORS)))``."""
    return bool(np.all(np.isin(zone, list(ZONE_COLORS))))


def obstacle_shapes(obstacles: Any) -> ObstacleShapes | None:
    """Validated float copies of duck-typed obstacles (``kind, center, radius, lo, hi``); None if none."""
    if obstacles is None:
        return None
    try:
        kind = np.array(obstacles.kind).reshape(-1)
        count = len(kind)
        arrays = [_finite_array(np.asarray(getattr(obstacles, name), dtype=float).reshape(shape), shape, name)
                  for name, shape in (("center", (count, 3)), ("radius", (count,)), ("lo", (count, 3)),
                                      ("hi", (count, 3)))]
    except (AttributeError, TypeError, ValueError) as exc:
        raise ValueError(f"obstacles need arrays kind (O,), center (O, 3), radius (O,), lo, hi (O, 3): {exc}") from exc
    if not count:
        return None
    if not np.all(np.isin(kind, list(_MARKER_TYPE))):
        raise ValueError(f"obstacle kinds must be 0 (sphere), 1 (cylinder) or 2 (box), got {kind.tolist()}")
    shapes = ObstacleShapes(kind.astype(np.int64), *arrays)
    _, sizes = shapes.poses_and_sizes()
    if np.any(sizes <= 0.0):
        raise ValueError(f"every obstacle needs a positive size, got extents {sizes.tolist()}")
    return shapes


def scene_markers(stamp_s: float, uav_ids: Sequence[int], uav_positions: np.ndarray, zones: np.ndarray,
                  target: np.ndarray, attacker_position: np.ndarray | None, attacker_radius: float,
                  edges: Iterable[tuple[int, int]], food_estimates: np.ndarray | None = None,
                  attacker_estimates: np.ndarray | None = None, frame_id: str = WORLD_FRAME, *,
                  previous_ids: Iterable[MarkerKey] = (), wind: np.ndarray | None = None,
                  obstacles: Any = None, target_path: np.ndarray | None = None) -> MarkerArray:
    """The scene at simulated time ``stamp_s`` as a MarkerArray (see the module docstring for its markers).

    ``uav_ids[i]`` is the agent id of row ``i`` of ``uav_positions`` (N, 3), ``zones`` (N,) and the
    estimates; ``edges`` are pairs of those rows. ``attacker_position`` None draws no attacker, (3,) one,
    (K, 3) K (row j = attacker j); ``attacker_estimates`` (N, 3) are of one attacker, (N, K, 3) of each
    (see the module docstring). Estimates None draw no estimate points, ``wind`` None (still air) no
    wind arrow, ``obstacles`` None (or none) no obstacles, ``target_path`` (P, 3) None (or fewer than 2
    points) no target path. ``previous_ids`` are the (namespace, id) keys shown before
    (:func:`shown_ids` of the previous array): those not drawn now come first, as DELETE markers.
    """
    s = scene(stamp_s, uav_ids, uav_positions, zones, target, attacker_position, attacker_radius, edges,
              food_estimates, attacker_estimates, wind, obstacles=obstacles, target_path=target_path)
    path_points = None if s.target_path is None else [_point(p) for p in s.target_path]
    return _scene_markers(s, frame_id, previous_ids, path_points)


def _scene_markers(s: Scene, frame_id: str, previous_ids: Iterable[MarkerKey],
                   path_points: list[Point] | None) -> MarkerArray:
    """The markers of the validated scene ``s``; ``path_points`` are the target path's (None: no path)."""
    stamp = stamp_from_seconds(s.stamp_s)
    added: list[Marker] = []

    def add(ns: str, marker_id: int, marker_type: int, color: RGBA, scale: tuple[float, float, float],
            position: np.ndarray | None = None, points: np.ndarray | list[Point] | None = None) -> None:
        marker = _marker(stamp, frame_id, ns, marker_id, Marker.ADD)
        marker.type = marker_type
        marker.color = _color(color)
        marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
        if position is not None:
            marker.pose.position = _point(position)
        if points is not None:
            marker.points = points if isinstance(points, list) else [_point(p) for p in points]
        added.append(marker)

    for k, p, z in zip(s.uav_ids, s.uav_positions, s.zones, strict=True):
        add(NS_UAV, k, Marker.SPHERE, ZONE_COLORS[int(z)], (UAV_DIAMETER,) * 3, position=p)
    r = s.attacker_radius
    for j, a in enumerate(s.attacker_positions):
        colors = attacker_colors(j)
        body_id, danger_id, warning_id = attacker_marker_ids(j)
        add(NS_ATTACKER, body_id, Marker.CUBE, colors.body, (ATTACKER_SIZE,) * 3, a)
        add(NS_ATTACKER, danger_id, Marker.SPHERE, colors.danger, (2.0 * r,) * 3, a)
        add(NS_ATTACKER, warning_id, Marker.SPHERE, colors.warning, (4.0 * r,) * 3, a)
    add(NS_TARGET, SINGLE_ID, Marker.LINE_LIST, TARGET_COLOR, (TARGET_LINE_WIDTH, 0.0, 0.0),
        points=target_cross(s.target))
    add(NS_EDGES, SINGLE_ID, Marker.LINE_LIST, EDGE_COLOR, (EDGE_LINE_WIDTH, 0.0, 0.0),
        points=s.uav_positions[s.edges.reshape(-1)])
    point_scale = (ESTIMATE_POINT_SIZE, ESTIMATE_POINT_SIZE, 0.0)
    if s.food_estimates is not None:
        add(NS_FOOD_ESTIMATES, SINGLE_ID, Marker.POINTS, FOOD_ESTIMATE_COLOR, point_scale,
            points=s.food_estimates[np.all(np.isfinite(s.food_estimates), axis=1)])
    if s.attacker_estimates is not None:
        for j in range(s.attacker_estimates.shape[1]):
            estimates = s.attacker_estimates[:, j]
            add(NS_ATTACKER_ESTIMATES, j, Marker.POINTS, attacker_colors(j).estimate, point_scale,
                points=estimates[np.all(np.isfinite(estimates), axis=1)])
    if s.wind is not None and len(s.uav_ids):
        head = (WIND_ARROW_SHAFT, 2 * WIND_ARROW_SHAFT, 3 * WIND_ARROW_SHAFT)
        add(NS_WIND, SINGLE_ID, Marker.ARROW, WIND_COLOR, head, points=wind_arrow(s.uav_positions, s.wind))
    if s.obstacles is not None:
        centers, sizes = s.obstacles.poses_and_sizes()
        for row, (kind, center, size) in enumerate(zip(s.obstacles.kind, centers, sizes, strict=True)):
            add(NS_OBSTACLES, row, _MARKER_TYPE[int(kind)], OBSTACLE_COLOR, tuple(size), position=center)
    if path_points is not None:
        add(NS_TARGET_PATH, SINGLE_ID, Marker.LINE_STRIP, TARGET_PATH_COLOR, (TARGET_PATH_WIDTH, 0.0, 0.0),
            points=list(path_points))

    shown = {(m.ns, m.id) for m in added}
    gone = sorted(set(previous_ids) - shown)
    deletions = [_marker(stamp, frame_id, ns, marker_id, Marker.DELETE) for ns, marker_id in gone]
    return MarkerArray(markers=deletions + added)


def target_cross(target: np.ndarray, arm: float = TARGET_ARM) -> np.ndarray:
    """The 4 LINE_LIST points of a horizontal x of stroke length ``arm`` centred on ``target``; (4, 3)."""
    h = 0.5 * arm / math.sqrt(2.0)
    offsets = np.array([[-h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0], [h, -h, 0.0]])
    return np.asarray(target, dtype=float) + offsets


def wind_arrow(uav_positions: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """The 2 ARROW points of the wind marker: tail above the fleet's centroid, WIND_ARROW_SCALE m per m/s."""
    tail = np.mean(uav_positions, axis=0) + np.array([0.0, 0.0, WIND_ARROW_LIFT])
    return np.stack([tail, tail + WIND_ARROW_SCALE * np.asarray(wind, dtype=float)])


def shown_ids(markers: MarkerArray) -> frozenset[MarkerKey]:
    """The (namespace, id) keys a MarkerArray leaves on screen: those of its ADD markers."""
    return frozenset((m.ns, m.id) for m in markers.markers if m.action == Marker.ADD)


class TargetPath:
    """The target's past positions: a point whenever it has moved ``spacing`` m from the last one kept.

    At most ``max_points`` are kept (the oldest go first); :attr:`points` ends at the latest target given.
    """

    def __init__(self, spacing: float = TARGET_PATH_SPACING, max_points: int = TARGET_PATH_MAX_POINTS) -> None:
        if not spacing >= 0.0 or int(max_points) < 2:
            raise ValueError(f"spacing must be >= 0 and max_points >= 2, got {spacing!r}, {max_points!r}")
        self.spacing = float(spacing)
        self._kept: deque[np.ndarray] = deque(maxlen=int(max_points) - 1)
        self._kept_points: deque[Point] = deque(maxlen=int(max_points) - 1)  # the same, as messages
        self._latest: np.ndarray | None = None

    def add(self, target: np.ndarray) -> None:
        """Note the target's position now (a finite (3,) array)."""
        p = _finite_array(target, (3,), "target")
        moved = float(np.linalg.norm(p - self._kept[-1])) if self._kept else math.inf
        if moved > 0.0 and moved >= self.spacing:
            self._kept.append(p)
            self._kept_points.append(_point(p))
        self._latest = p

    def _ends_kept(self) -> bool:
        return self._latest is None or bool(np.array_equal(self._latest, self._kept[-1]))

    @property
    def points(self) -> np.ndarray | None:
        """(P, 3) the path up to the latest target, or None while it has not moved (fewer than 2 points)."""
        rows = list(self._kept) + ([] if self._ends_kept() else [self._latest])
        return np.array(rows) if len(rows) >= 2 else None

    def messages(self) -> list[Point] | None:
        """:attr:`points` as geometry_msgs Points (the kept ones are built once, not per call)."""
        rows = list(self._kept_points) + ([] if self._ends_kept() else [_point(self._latest)])
        return rows if len(rows) >= 2 else None

    def clear(self) -> None:
        self._kept.clear()
        self._kept_points.clear()
        self._latest = None


class SceneMarkers:
    """:func:`scene_markers` with the previous call's keys remembered, so vanished markers get deleted.

    With ``track_target`` every :meth:`update` adds its ``target`` to :attr:`path` (a :class:`TargetPath` of
    ``path_spacing``, ``path_max_points``), drawn as ``target_path`` once the target has moved.
    """

    def __init__(self, frame_id: str = WORLD_FRAME, *, track_target: bool = False,
                 path_spacing: float = TARGET_PATH_SPACING, path_max_points: int = TARGET_PATH_MAX_POINTS) -> None:
        self.frame_id = frame_id
        self.shown: frozenset[MarkerKey] = frozenset()
        self.path: TargetPath | None = TargetPath(path_spacing, path_max_points) if track_target else None

    @property
    def target_path(self) -> np.ndarray | None:
        """(P, 3) the tracked target path (None without ``track_target`` or while the target has not moved)."""
        return None if self.path is None else self.path.points

    def update(self, stamp_s: float, uav_ids: Sequence[int], uav_positions: np.ndarray, zones: np.ndarray,
               target: np.ndarray, attacker_position: np.ndarray | None, attacker_radius: float,
               edges: Iterable[tuple[int, int]], food_estimates: np.ndarray | None = None,
               attacker_estimates: np.ndarray | None = None, wind: np.ndarray | None = None, *,
               obstacles: Any = None, target_path: np.ndarray | None = None) -> MarkerArray:
        """The MarkerArray of this instant, with DELETE markers for what the last call showed and this one not.

        A ``target_path`` given replaces the tracked one in this array.
        """
        s = scene(stamp_s, uav_ids, uav_positions, zones, target, attacker_position, attacker_radius, edges,
                  food_estimates, attacker_estimates, wind, obstacles=obstacles, target_path=target_path)
        if self.path is not None:
            self.path.add(s.target)
        if s.target_path is not None:
            path_points = [_point(p) for p in s.target_path]
        else:
            path_points = None if self.path is None else self.path.messages()
        markers = _scene_markers(s, self.frame_id, self.shown, path_points)
        self.shown = shown_ids(markers)
        return markers

    def clear(self, stamp_s: float) -> MarkerArray:
        """DELETE markers for everything shown (e.g. on shutdown); afterwards nothing counts as shown."""
        stamp = stamp_from_seconds(float(stamp_s))
        markers = MarkerArray(markers=[_marker(stamp, self.frame_id, ns, marker_id, Marker.DELETE)
                                       for ns, marker_id in sorted(self.shown)])
        self.shown = frozenset()
        return markers


# ----------------------------------------------------------------------------------------------
# helpers

def _marker(stamp: Time, frame_id: str, ns: str, marker_id: int, action: int) -> Marker:
    marker = Marker(ns=ns, id=int(marker_id), action=action, lifetime=Duration(sec=0, nanosec=0),
                    frame_locked=False)
    marker.header.stamp = stamp
    marker.header.frame_id = frame_id
    marker.pose.orientation.w = 1.0
    return marker


def _color(rgba: RGBA) -> ColorRGBA:
    """ColorRGBA holds float32: round here, so a subscriber decodes exactly the message that was built."""
    r, g, b, a = (float(np.float32(c)) for c in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _finite_array(value: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite with shape {shape}, got {arr!r}")
    return arr


def _path(value: np.ndarray | None) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.array(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"target_path must be finite with shape (P, 3), got {arr.shape}")
    return arr if len(arr) >= 2 else None


def _attackers(value: np.ndarray | None) -> np.ndarray:
    """(K, 3) finite attacker positions from None (K = 0), a (3,) position (K = 1) or a (K, 3) array."""
    if value is None:
        return np.zeros((0, 3))
    arr = np.array(value, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"attacker_position must be finite with shape (3,) or (K, 3), got {arr!r}")
    return arr


def _attacker_estimates(value: np.ndarray | None, n: int) -> np.ndarray | None:
    """(N, K, 3) from None (None), (N, 3) estimates of one attacker (K = 1) or (N, K, 3) estimates of K."""
    if value is None:
        return None
    arr = np.array(value, dtype=float)
    if arr.ndim == 2 and arr.shape == (n, 3):
        return arr[:, None, :]
    if arr.ndim == 3 and arr.shape[0] == n and arr.shape[2] == 3:
        return arr
    raise ValueError(f"attacker_estimates must have shape ({n}, 3) or ({n}, K, 3), got {arr.shape}")


def _estimates(value: np.ndarray | None, n: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.array(value, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    return arr
