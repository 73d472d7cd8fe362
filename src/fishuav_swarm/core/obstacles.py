"""Static obstacles, SPEC §8.2: signed distances, normals, avoidance, line of sight and the config encoding.

Three shapes, all in world ENU: a sphere {centre, radius}, a vertical capped cylinder {axis point (x, y),
radius, z_min, z_max} and an axis-aligned box {min, max}. φ_o(x) is the exact Euclidean signed distance to
the surface of obstacle o (> 0 outside, < 0 inside) and n_o(x) = ∇φ_o its outward unit normal.

Avoidance (:func:`avoid_obstacles`) runs after the separation guard of §4.5b; it is the §8.2 rule revised
where the closed-loop harness showed it stalling (the changes and their numbers are in its docstring; the
draft is kept as :func:`avoid_obstacles_draft`). Line of sight: :func:`segment_blocked`. Config:
:func:`obstacles_from_config` / :func:`obstacles_to_config` / :func:`check_clear_of`; layouts are generated
by ``python -m fishuav_swarm.obstacle_layout``.

The per-(point, obstacle) loops are compiled with numba (``cache=True``); every kernel has a NumPy oracle
in ``test/test_obstacles.py``. Pure core: no ROS client library.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np

from fishuav_dynamics.core.paramspec import ConfigError
from fishuav_swarm.core.combination import clip_speed
from fishuav_swarm.core.named_entries import ENTRY_NAME, check_listed_names, listed_names

SPHERE, CYLINDER, BOX = 0, 1, 2
SHAPES = ("sphere", "cylinder", "box")  # index = kind
CONFIG_PREFIX = "world.obstacles"
MIN_PREDICTED_CLEARANCE = 0.05  # m, floor of d̂ in the repulsion of the SPEC §8.2 draft
NAME_PATTERN = ENTRY_NAME  # an obstacle name (a plain ROS parameter segment)


@dataclasses.dataclass(frozen=True, eq=False)
class Obstacles:
    """O obstacles as arrays (read-only float64 copies; rows in ``names`` order), SPEC §8.2.

    ``kind`` (O,) SPHERE=0 | CYLINDER=1 | BOX=2; ``center`` (O, 3): sphere centre, cylinder axis point
    (x, y, 0), box midpoint; ``radius`` (O,): sphere/cylinder radius, 0 for a box; ``lo``/``hi`` (O, 3): the
    axis-aligned bounds of every shape (box min/max; cylinder z_min/z_max in ``lo[:, 2]``/``hi[:, 2]``).
    Build them with :func:`sphere`, :func:`cylinder`, :func:`box` and :func:`combine` (not validated), or
    from a config tree with :func:`obstacles_from_config` (validated).
    """

    names: tuple[str, ...]
    kind: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    # (O, 11) packed for the kernels: [kind, centre (3), radius, lo (3), hi (3)]
    table: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        count = len(self.names)
        arrays = {"kind": (np.int64, (count,)), "center": (np.float64, (count, 3)),
                  "radius": (np.float64, (count,)), "lo": (np.float64, (count, 3)), "hi": (np.float64, (count, 3))}
        for field, (dtype, shape) in arrays.items():
            value = np.array(getattr(self, field), dtype=dtype).reshape(shape)
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        object.__setattr__(self, "names", tuple(str(name) for name in self.names))
        if len(set(self.names)) != count:
            raise ValueError(f"obstacle names are not unique: {self.names}")
        if np.any((self.kind < SPHERE) | (self.kind > BOX)):
            raise ValueError(f"unknown obstacle kind in {self.kind}")
        table = np.ascontiguousarray(np.column_stack([self.kind.astype(float), self.center, self.radius, self.lo,
                                                      self.hi]).reshape(count, 11))
        table.setflags(write=False)
        object.__setattr__(self, "table", table)

    @classmethod
    def empty(cls) -> Obstacles:
        """No obstacles (every distance is +inf, nothing is blocked)."""
        return cls(names=(), kind=np.zeros(0), center=np.zeros((0, 3)), radius=np.zeros(0), lo=np.zeros((0, 3)),
                   hi=np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.names)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding boxes (lo, hi), each (O, 3)."""
        return self.lo, self.hi

    def index(self, name: str) -> int:
        """Row of the obstacle called ``name``."""
        return self.names.index(name)

    def shape_name(self, row: int) -> str:
        """'sphere' | 'cylinder' | 'box' of row ``row``."""
        return SHAPES[int(self.kind[row])]


def sphere(name: str, center: Sequence[float], radius: float) -> Obstacles:
    """One sphere {centre, radius}, SPEC §8.2."""
    c = np.asarray(center, dtype=float).reshape(3)
    return Obstacles((name,), [SPHERE], [c], [radius], [c - radius], [c + radius])


def cylinder(name: str, center: Sequence[float], radius: float, z_min: float, z_max: float) -> Obstacles:
    """One vertical capped cylinder {axis point (x, y), radius, z_min, z_max}, SPEC §8.2."""
    x, y = (float(v) for v in np.asarray(center, dtype=float).reshape(2))
    return Obstacles((name,), [CYLINDER], [(x, y, 0.0)], [radius], [(x - radius, y - radius, z_min)],
                     [(x + radius, y + radius, z_max)])


def box(name: str, lo: Sequence[float], hi: Sequence[float]) -> Obstacles:
    """One axis-aligned box {min, max}, SPEC §8.2."""
    lo_ = np.asarray(lo, dtype=float).reshape(3)
    hi_ = np.asarray(hi, dtype=float).reshape(3)
    return Obstacles((name,), [BOX], [0.5 * (lo_ + hi_)], [0.0], [lo_], [hi_])


def combine(*parts: Obstacles) -> Obstacles:
    """The obstacles of every part, in order (names must stay unique)."""
    parts = tuple(p for p in parts if len(p))
    if not parts:
        return Obstacles.empty()
    return Obstacles(names=sum((p.names for p in parts), ()), kind=np.concatenate([p.kind for p in parts]),
                     center=np.concatenate([p.center for p in parts]),
                     radius=np.concatenate([p.radius for p in parts]),
                     lo=np.concatenate([p.lo for p in parts]), hi=np.concatenate([p.hi for p in parts]))


# ----------------------------------------------------------------------------------------------------------
# φ_o and n_o = ∇φ_o, one (point, obstacle) pair


@numba.njit(cache=True, inline="always")
def _sdf_one(px: float, py: float, pz: float, kind: int, cx: float, cy: float, cz: float, radius: float,
             lx: float, ly: float, lz: float, hx: float, hy: float, hz: float) -> tuple[float, float, float, float]:
    """(φ, n_x, n_y, n_z) of one point and one obstacle (scalars: kind, centre, radius, lo, hi), SPEC §8.2.

    n is a unit vector everywhere; where ∇φ is undefined it is a fixed choice: +z at a sphere centre, +x
    radially on a cylinder axis, on a medial surface inside the first axis of the tie (radial before the
    cap for a cylinder), with sign + at a midplane.
    """
    if kind == 0:  # sphere: φ = ‖x − c‖ − r
        dx = px - cx
        dy = py - cy
        dz = pz - cz
        rho = math.sqrt(dx * dx + dy * dy + dz * dz)
        if rho > 0.0:
            return rho - radius, dx / rho, dy / rho, dz / rho
        return -radius, 0.0, 0.0, 1.0
    if kind == 1:  # capped vertical cylinder: the 2-D box SDF of (ρ − r, max(z_min − z, z − z_max))
        dx = px - cx
        dy = py - cy
        rho = math.sqrt(dx * dx + dy * dy)
        ux = 1.0
        uy = 0.0
        if rho > 0.0:
            ux = dx / rho
            uy = dy / rho
        dr = rho - radius
        dz = pz - hz
        zs = 1.0
        if lz - pz > dz:
            dz = lz - pz
            zs = -1.0
        if dr > 0.0 and dz > 0.0:
            outside = math.sqrt(dr * dr + dz * dz)
            return outside, dr / outside * ux, dr / outside * uy, dz / outside * zs
        if dr > 0.0 or (dz <= 0.0 and dr >= dz):
            return dr, ux, uy, 0.0
        return dz, 0.0, 0.0, zs
    # axis-aligned box: q_i = max(lo_i − x_i, x_i − hi_i), φ = ‖max(q, 0)‖ + min(max_i q_i, 0)
    q0 = px - hx
    s0 = 1.0
    if lx - px > q0:
        q0 = lx - px
        s0 = -1.0
    q1 = py - hy
    s1 = 1.0
    if ly - py > q1:
        q1 = ly - py
        s1 = -1.0
    q2 = pz - hz
    s2 = 1.0
    if lz - pz > q2:
        q2 = lz - pz
        s2 = -1.0
    o0 = max(q0, 0.0)
    o1 = max(q1, 0.0)
    o2 = max(q2, 0.0)
    outside = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if outside > 0.0:
        return outside, s0 * o0 / outside, s1 * o1 / outside, s2 * o2 / outside
    if q0 >= q1 and q0 >= q2:
        return q0, s0, 0.0, 0.0
    if q1 >= q2:
        return q1, 0.0, s1, 0.0
    return q2, 0.0, 0.0, s2


@numba.njit(cache=True, inline="always")
def _sdf_at(px: float, py: float, pz: float, o: int, table: np.ndarray) -> tuple[float, float, float, float]:
    """:func:`_sdf_one` of obstacle row o of the packed (O, 11) table [kind, centre, radius, lo, hi]."""
    return _sdf_one(px, py, pz, int(table[o, 0]), table[o, 1], table[o, 2], table[o, 3], table[o, 4], table[o, 5],
                    table[o, 6], table[o, 7], table[o, 8], table[o, 9], table[o, 10])


@numba.njit(cache=True, inline="always")
def _box_gap_squared(px: float, py: float, pz: float, o: int, table: np.ndarray) -> float:
    """Squared distance from x to obstacle o's bounding box (0 inside): a lower bound of max(φ_o, 0)²."""
    gx = max(table[o, 5] - px, px - table[o, 8], 0.0)
    gy = max(table[o, 6] - py, py - table[o, 9], 0.0)
    gz = max(table[o, 7] - pz, pz - table[o, 10], 0.0)
    return gx * gx + gy * gy + gz * gz


@numba.njit(cache=True)
def _clearance_kernel(points: np.ndarray, table: np.ndarray) -> np.ndarray:
    """min_o φ_o (P,), +inf with no obstacles; obstacles whose bounding box is farther than the best are skipped."""
    count = points.shape[0]
    best = np.full(count, np.inf)
    for p in range(count):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        low = np.inf
        for o in range(table.shape[0]):
            if low > 0.0 and _box_gap_squared(px, py, pz, o, table) >= low * low:
                continue
            phi = _sdf_at(px, py, pz, o, table)[0]
            if phi < low:
                low = phi
        best[p] = low
    return best


@numba.njit(cache=True)
def _sdf_kernel(points: np.ndarray, table: np.ndarray) -> np.ndarray:
    """φ (P, O)."""
    count = points.shape[0]
    phi = np.empty((count, table.shape[0]))
    for p in range(count):
        for o in range(table.shape[0]):
            phi[p, o] = _sdf_at(points[p, 0], points[p, 1], points[p, 2], o, table)[0]
    return phi


@numba.njit(cache=True)
def _sdf_normal_kernel(points: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """φ (P, O) and n (P, O, 3)."""
    count = points.shape[0]
    phi = np.empty((count, table.shape[0]))
    normal = np.empty((count, table.shape[0], 3))
    for p in range(count):
        for o in range(table.shape[0]):
            d, nx, ny, nz = _sdf_at(points[p, 0], points[p, 1], points[p, 2], o, table)
            phi[p, o] = d
            normal[p, o, 0] = nx
            normal[p, o, 1] = ny
            normal[p, o, 2] = nz
    return phi, normal


@numba.njit(cache=True)
def _nearest_kernel(points: np.ndarray, table: np.ndarray,
                    sensing_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, φ and n of the obstacle with the least φ ≤ range per point (−1, +inf, 0 if none); lowest row on ties."""
    count = points.shape[0]
    row = np.full(count, -1, dtype=np.int64)
    distance = np.full(count, np.inf)
    normal = np.zeros((count, 3))
    for p in range(count):
        for o in range(table.shape[0]):
            d, nx, ny, nz = _sdf_at(points[p, 0], points[p, 1], points[p, 2], o, table)
            if d <= sensing_range and d < distance[p]:
                row[p] = o
                distance[p] = d
                normal[p, 0] = nx
                normal[p, 1] = ny
                normal[p, 2] = nz
    return row, distance, normal


def _points(points: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))


def _table(obstacles: Obstacles) -> np.ndarray:
    return obstacles.table


def signed_distance(points: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """φ_o(x) (P, O): exact Euclidean signed distance to each obstacle's surface, > 0 outside, SPEC §8.2."""
    return _sdf_kernel(_points(points), _table(obstacles))


def outward_normal(points: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """n_o(x) = ∇φ_o(x) (P, O, 3), unit, outside and inside (fixed choices where ∇φ is undefined), SPEC §8.2."""
    return _sdf_normal_kernel(_points(points), _table(obstacles))[1]


def distance_and_normal(points: np.ndarray, obstacles: Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """(φ (P, O), n (P, O, 3)) in one pass, SPEC §8.2 (the sensing of a UAV: what it knows of each obstacle)."""
    return _sdf_normal_kernel(_points(points), _table(obstacles))


def nearest(points: np.ndarray, obstacles: Obstacles,
            sensing_range: float = math.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closest sensed obstacle per point, SPEC §8.2 sensing (φ_o(x) ≤ R_o).

    Returns (row (P,) int, −1 if none; φ (P,), +inf if none; n (P, 3), 0 if none).
    """
    return _nearest_kernel(_points(points), _table(obstacles), float(sensing_range))


def clearance(points: np.ndarray, obstacles: Obstacles, body_radius: float) -> np.ndarray:
    """min_o φ_o(x) − r_b (P,), +inf with no obstacles (SPEC §8.2 metric "minimum clearance")."""
    return _clearance_kernel(_points(points), _table(obstacles)) - body_radius


def collisions(points: np.ndarray, obstacles: Obstacles, body_radius: float) -> np.ndarray:
    """φ_o(x) < r_b for some o (P,) bool (SPEC §8.2 metric "obstacle collisions")."""
    return clearance(points, obstacles, body_radius) < 0.0


# ----------------------------------------------------------------------------------------------------------
# Line of sight (SPEC §8.2 `world.occlusion`)


@numba.njit(cache=True)
def _quadratic_interval(a: float, b: float, c: float) -> tuple[bool, float, float]:
    """{t : a t² + b t + c ≤ 0} for a ≥ 0 as (nonempty, t0, t1); the whole line if a = 0 and c ≤ 0."""
    if a <= 0.0:
        if c <= 0.0:
            return True, -np.inf, np.inf
        return False, 0.0, 0.0
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return False, 0.0, 0.0
    root = math.sqrt(disc)
    q = -0.5 * (b + root) if b >= 0.0 else -0.5 * (b - root)  # stable roots q/a and c/q
    if q == 0.0:
        return True, 0.0, 0.0
    t0 = q / a
    t1 = c / q
    if t0 > t1:
        t0, t1 = t1, t0
    return True, t0, t1


@numba.njit(cache=True)
def _slab(start: float, step: float, low: float, high: float, t0: float, t1: float) -> tuple[bool, float, float]:
    """Clip the parameter interval [t0, t1] of x(t) = start + t·step to low ≤ x ≤ high."""
    if step == 0.0:
        return (low <= start <= high), t0, t1
    ta = (low - start) / step
    tb = (high - start) / step
    if ta > tb:
        ta, tb = tb, ta
    t0 = max(t0, ta)
    t1 = min(t1, tb)
    return t0 <= t1, t0, t1


@numba.njit(cache=True)
def _segment_hits(ax: float, ay: float, az: float, bx: float, by: float, bz: float, o: int,
                  table: np.ndarray) -> bool:
    """Whether the closed segment a→b meets the closed solid of obstacle row o (φ ≤ 0 at some point)."""
    kind = int(table[o, 0])
    radius = table[o, 4]
    dx = bx - ax
    dy = by - ay
    dz = bz - az
    if kind == 0:  # sphere: ‖a + t d − c‖² ≤ r², t ∈ [0, 1]
        fx = ax - table[o, 1]
        fy = ay - table[o, 2]
        fz = az - table[o, 3]
        ok, t0, t1 = _quadratic_interval(dx * dx + dy * dy + dz * dz, 2.0 * (fx * dx + fy * dy + fz * dz),
                                         fx * fx + fy * fy + fz * fz - radius * radius)
        return ok and t0 <= 1.0 and t1 >= 0.0
    if kind == 1:  # cylinder: radial quadratic ∩ z slab ∩ [0, 1]
        fx = ax - table[o, 1]
        fy = ay - table[o, 2]
        ok, t0, t1 = _quadratic_interval(dx * dx + dy * dy, 2.0 * (fx * dx + fy * dy),
                                         fx * fx + fy * fy - radius * radius)
        if not ok:
            return False
        t0 = max(t0, 0.0)
        t1 = min(t1, 1.0)
        if t0 > t1:
            return False
        ok, t0, t1 = _slab(az, dz, table[o, 7], table[o, 10], t0, t1)
        return ok
    ok, t0, t1 = _slab(ax, dx, table[o, 5], table[o, 8], 0.0, 1.0)  # box: three slabs
    if not ok:
        return False
    ok, t0, t1 = _slab(ay, dy, table[o, 6], table[o, 9], t0, t1)
    if not ok:
        return False
    ok, t0, t1 = _slab(az, dz, table[o, 7], table[o, 10], t0, t1)
    return ok


@numba.njit(cache=True, inline="always")
def _segment_near(ax: float, ay: float, az: float, bx: float, by: float, bz: float, o: int,
                  table: np.ndarray) -> bool:
    """Whether the segment's bounding box overlaps obstacle o's (else it cannot meet o)."""
    return not (max(ax, bx) < table[o, 5] or min(ax, bx) > table[o, 8] or max(ay, by) < table[o, 6]
                or min(ay, by) > table[o, 9] or max(az, bz) < table[o, 7] or min(az, bz) > table[o, 10])


@numba.njit(cache=True)
def _segment_kernel(a: np.ndarray, b: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(P, O) bool: segment p meets obstacle o."""
    count = a.shape[0]
    hits = np.zeros((count, table.shape[0]), dtype=np.bool_)
    for p in range(count):
        for o in range(table.shape[0]):
            if _segment_near(a[p, 0], a[p, 1], a[p, 2], b[p, 0], b[p, 1], b[p, 2], o, table):
                hits[p, o] = _segment_hits(a[p, 0], a[p, 1], a[p, 2], b[p, 0], b[p, 1], b[p, 2], o, table)
    return hits


@numba.njit(cache=True)
def _blocked_kernel(a: np.ndarray, b: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(P,) bool: segment p meets some obstacle (stops at the first)."""
    count = a.shape[0]
    blocked = np.zeros(count, dtype=np.bool_)
    for p in range(count):
        for o in range(table.shape[0]):
            if (_segment_near(a[p, 0], a[p, 1], a[p, 2], b[p, 0], b[p, 1], b[p, 2], o, table)
                    and _segment_hits(a[p, 0], a[p, 1], a[p, 2], b[p, 0], b[p, 1], b[p, 2], o, table)):
                blocked[p] = True
                break
    return blocked


def segment_hits(a: np.ndarray, b: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """(P, O) bool: whether segment a_p→b_p meets the closed solid of obstacle o (exact), SPEC §8.2 occlusion."""
    a = _points(a)
    b = np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=float).reshape(-1, 3), a.shape))
    return _segment_kernel(a, b, _table(obstacles))


def segment_blocked(a: np.ndarray, b: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """(P,) bool: the segment a→b crosses some obstacle (line of sight lost), SPEC §8.2 `world.occlusion`.

    Exact: slab test for boxes, quadratics in t for spheres and the cylinder mantle, z slabs for its caps
    (after a bounding-box overlap test). A segment that only touches a surface counts as blocked (closed
    solids); a zero-length segment is blocked iff its point is in a solid.
    """
    a = _points(a)
    b = np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=float).reshape(-1, 3), a.shape))
    return _blocked_kernel(a, b, _table(obstacles))


# ----------------------------------------------------------------------------------------------------------
# Avoidance, SPEC §8.2 (revised: see avoid_obstacles)


@numba.njit(cache=True)
def _plane_unit(wx: float, wy: float, wz: float, nx: float, ny: float, nz: float,
                scale: float) -> tuple[bool, float, float, float]:
    """Unit of the projection of w on the plane ⟂ n, if its norm exceeds 1e-6·scale."""
    dot = wx * nx + wy * ny + wz * nz
    tx = wx - dot * nx
    ty = wy - dot * ny
    tz = wz - dot * nz
    norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    if norm > 1e-6 * scale:
        return True, tx / norm, ty / norm, tz / norm
    return False, 0.0, 0.0, 0.0


@numba.njit(cache=True)
def _exit_cost(px: float, py: float, pz: float, ex: float, ey: float, ez: float, fx: float, fy: float, fz: float,
               gx: float, gy: float, gz: float, o: int, table: np.ndarray) -> float:
    """Length of x → e1 → g, or x → e1 → e2 → g if obstacle o still hides g from e1."""
    first = math.sqrt((ex - px) ** 2 + (ey - py) ** 2 + (ez - pz) ** 2)
    if _segment_hits(ex, ey, ez, gx, gy, gz, o, table):
        return (first + math.sqrt((fx - ex) ** 2 + (fy - ey) ** 2 + (fz - ez) ** 2)
                + math.sqrt((gx - fx) ** 2 + (gy - fy) ** 2 + (gz - fz) ** 2))
    return first + math.sqrt((gx - ex) ** 2 + (gy - ey) ** 2 + (gz - ez) ** 2)


@numba.njit(cache=True)
def _box_exit(px: float, py: float, pz: float, gx: float, gy: float, gz: float, o: int, table: np.ndarray,
              margin: float) -> tuple[float, float, float, float, float, float]:
    """Cheapest way past a box that hides the goal: (e1, e2) over the edges of the face in front of x.

    Face axis i = argmax_i q_i (the face x is most in front of). Candidates: for each other axis j and side,
    e1 = x with x_j moved to lo_j − m or hi_j + m (never backwards), e2 = e1 moved along i past the far face
    (± m); cost |x − e1| + |e1 − g|, or via e2 when the box still hides g from e1. Ties keep the first
    candidate (axes in order, low side first).
    """
    q0 = max(table[o, 5] - px, px - table[o, 8])
    q1 = max(table[o, 6] - py, py - table[o, 9])
    q2 = max(table[o, 7] - pz, pz - table[o, 10])
    face = 0
    if q1 > q0:
        face = 1
    if q2 > max(q0, q1):
        face = 2
    coordinate = px if face == 0 else (py if face == 1 else pz)
    if coordinate < 0.5 * (table[o, 5 + face] + table[o, 8 + face]):
        far = table[o, 8 + face] + margin
    else:
        far = table[o, 5 + face] - margin
    best = np.inf
    result = (px, py, pz, px, py, pz)
    for axis in range(3):
        if axis == face:
            continue
        coordinate = px if axis == 0 else (py if axis == 1 else pz)
        for side in range(2):
            if side == 0:
                edge = min(coordinate, table[o, 5 + axis] - margin)
            else:
                edge = max(coordinate, table[o, 8 + axis] + margin)
            e1x = edge if axis == 0 else px
            e1y = edge if axis == 1 else py
            e1z = edge if axis == 2 else pz
            e2x = far if face == 0 else e1x
            e2y = far if face == 1 else e1y
            e2z = far if face == 2 else e1z
            cost = _exit_cost(px, py, pz, e1x, e1y, e1z, e2x, e2y, e2z, gx, gy, gz, o, table)
            if cost < best * (1.0 - 1e-12):
                best = cost
                result = (e1x, e1y, e1z, e2x, e2y, e2z)
    return result


@numba.njit(cache=True)
def _cylinder_tangent(px: float, py: float, pz: float, gx: float, gy: float, gz: float, fx: float, fy: float,
                      fz: float, nx: float, ny: float, nz: float, o: int, table: np.ndarray,
                      margin: float) -> tuple[bool, float, float, float]:
    """Tangent past a cylinder that hides the goal (mantle: around or over a cap; cap: out over the rim)."""
    cx = table[o, 1]
    cy = table[o, 2]
    radius = table[o, 4]
    z_lo = table[o, 7]
    z_hi = table[o, 10]
    wx = px - cx
    wy = py - cy
    rho = math.sqrt(wx * wx + wy * wy)
    if rho > 0.0:
        ux = wx / rho
        uy = wy / rho
    else:  # on the axis: out along the fallback's horizontal part, else east
        norm = math.sqrt(fx * fx + fy * fy)
        ux, uy = (fx / norm, fy / norm) if norm > 1e-9 else (1.0, 0.0)
    scale = max(math.sqrt((gx - px) ** 2 + (gy - py) ** 2 + (gz - pz) ** 2), 1.0)
    if rho > radius:  # mantle (or a rim): around, unless a cap is the shorter way
        hx = -ny  # horizontal tangent ẑ × n / ‖·‖ (n has a horizontal part here)
        hy = nx
        norm = math.sqrt(hx * hx + hy * hy)
        hx /= norm
        hy /= norm
        along = (gx - px) * hx + (gy - py) * hy
        if abs(along) <= 1e-9 * scale:
            along = fx * hx + fy * hy
        sign = 1.0 if along >= 0.0 else -1.0
        ax = cx + (radius + margin) * sign * hx
        ay = cy + (radius + margin) * sign * hy
        best = (math.sqrt((ax - px) ** 2 + (ay - py) ** 2)
                + math.sqrt((gx - ax) ** 2 + (gy - ay) ** 2 + (gz - pz) ** 2))
        result = (True, sign * hx, sign * hy, 0.0)
        for cap in range(2):
            zc = z_hi + margin if cap == 0 else z_lo - margin
            cost = _exit_cost(px, py, pz, px, py, zc, cx - (radius + margin) * ux, cy - (radius + margin) * uy, zc,
                              gx, gy, gz, o, table)
            if cost < best * (1.0 - 1e-12):
                best = cost
                result = _plane_unit(0.0, 0.0, zc - pz, nx, ny, nz, 1.0)
        return result
    far = z_lo - margin if pz >= 0.5 * (z_lo + z_hi) else z_hi + margin  # cap: out over the rim, then past
    best = np.inf
    exit_x = px
    exit_y = py
    for side in range(2):
        step = radius + margin - rho if side == 0 else -(radius + margin + rho)
        ex = px + step * ux
        ey = py + step * uy
        cost = _exit_cost(px, py, pz, ex, ey, pz, ex, ey, far, gx, gy, gz, o, table)
        if cost < best * (1.0 - 1e-12):
            best = cost
            exit_x = ex
            exit_y = ey
    return _plane_unit(exit_x - px, exit_y - py, 0.0, nx, ny, nz, 1.0)


@numba.njit(cache=True)
def _slide_tangent(px: float, py: float, pz: float, gx: float, gy: float, gz: float, fx: float, fy: float,
                   fz: float, nx: float, ny: float, nz: float, o: int, table: np.ndarray,
                   margin: float) -> tuple[bool, float, float, float]:
    """(blocked, t): the unit tangent along which removed speed is given back, and whether o hides the goal.

    Goal visible past o: t = unit projection of (g − x) on the plane ⟂ n (SPEC §8.2). Goal hidden by o
    (segment x→g meets o): past a box over the cheapest edge (:func:`_box_exit`), past a cylinder around or
    over a cap (:func:`_cylinder_tangent`), a sphere by the goal projection. Then the fallback's projection,
    then ẑ × n (x̂ × n for a horizontal surface).
    """
    scale = max(math.sqrt((gx - px) ** 2 + (gy - py) ** 2 + (gz - pz) ** 2), 1.0)
    blocked = _segment_hits(px, py, pz, gx, gy, gz, o, table)
    kind = int(table[o, 0])
    if blocked and kind == 2:
        e1x, e1y, e1z, e2x, e2y, e2z = _box_exit(px, py, pz, gx, gy, gz, o, table, margin)
        ok, tx, ty, tz = _plane_unit(e1x - px, e1y - py, e1z - pz, nx, ny, nz, 1.0)
        if ok:
            return True, tx, ty, tz
        ok, tx, ty, tz = _plane_unit(e2x - px, e2y - py, e2z - pz, nx, ny, nz, 1.0)
        if ok:
            return True, tx, ty, tz
    elif blocked and kind == 1:
        ok, tx, ty, tz = _cylinder_tangent(px, py, pz, gx, gy, gz, fx, fy, fz, nx, ny, nz, o, table, margin)
        if ok:
            return True, tx, ty, tz
    ok, tx, ty, tz = _plane_unit(gx - px, gy - py, gz - pz, nx, ny, nz, scale)
    if ok:
        return blocked, tx, ty, tz
    ok, tx, ty, tz = _plane_unit(fx, fy, fz, nx, ny, nz, 1.0)
    if ok:
        return blocked, tx, ty, tz
    if abs(nz) < 0.9:
        ok, tx, ty, tz = _plane_unit(-ny, nx, 0.0, nx, ny, nz, 1.0)
    else:
        ok, tx, ty, tz = _plane_unit(0.0, -nz, ny, nx, ny, nz, 1.0)
    return blocked, tx, ty, tz


@numba.njit(cache=True)
def _avoid_kernel(velocity: np.ndarray, position: np.ndarray, goal: np.ndarray, fallback: np.ndarray,
                  table: np.ndarray, noise: np.ndarray, sensing_range: float, body_radius: float, influence: float,
                  gain: float, horizon: float, standoff: float, margin: float, v_max: float) -> np.ndarray:
    """The revised SPEC §8.2 rule per agent (see :func:`avoid_obstacles`); rows with nothing active are copied."""
    batch = velocity.shape[0]
    count = table.shape[0]
    noisy = noise.shape[0] > 0
    reach = min(sensing_range, influence + body_radius)  # active: φ ≤ R_o and φ − r_b < d_o
    out = np.empty((batch, 3))
    rows = np.empty(count, dtype=np.int64)
    phis = np.empty(count)
    normals = np.empty((count, 3))
    floors = np.empty(count)
    for b in range(batch):
        px = position[b, 0]
        py = position[b, 1]
        pz = position[b, 2]
        active = 0
        for o in range(count):
            if not noisy and _box_gap_squared(px, py, pz, o, table) > reach * reach:
                continue  # φ_o ≥ the distance to o's bounding box > R_o or d_o + r_b
            phi, nx, ny, nz = _sdf_at(px, py, pz, o, table)
            if noisy:
                phi += noise[b, o]
            if phi > sensing_range or phi - body_radius >= influence:
                continue
            slot = active  # insertion: decreasing φ, ties in row order
            while slot > 0 and phis[slot - 1] < phi:
                rows[slot] = rows[slot - 1]
                phis[slot] = phis[slot - 1]
                normals[slot, 0] = normals[slot - 1, 0]
                normals[slot, 1] = normals[slot - 1, 1]
                normals[slot, 2] = normals[slot - 1, 2]
                slot -= 1
            rows[slot] = o
            phis[slot] = phi
            normals[slot, 0] = nx
            normals[slot, 1] = ny
            normals[slot, 2] = nz
            active += 1
        vx = velocity[b, 0]
        vy = velocity[b, 1]
        vz = velocity[b, 2]
        for k in range(active):
            nx = normals[k, 0]
            ny = normals[k, 1]
            nz = normals[k, 2]
            clear = phis[k] - body_radius
            share = min(max(1.0 - clear / influence, 0.0), 1.0)  # s of SPEC §8.2 step 2
            if clear >= standoff:
                floor = (standoff - clear) / horizon  # predicted clearance c + τ_o v·n ≥ c_min
            else:
                floor = gain * (standoff - clear)  # inside the standoff: out at k_o (c_min − c)
            floors[k] = floor
            normal_speed = vx * nx + vy * ny + vz * nz
            inward = max(-normal_speed, 0.0)
            bound = max(-(1.0 - share) * inward, floor)
            if normal_speed >= bound:
                continue
            lift = bound - normal_speed
            vx += lift * nx
            vy += lift * ny
            vz += lift * nz
            give = min(lift, inward)
            blocked, tx, ty, tz = _slide_tangent(px, py, pz, goal[b, 0], goal[b, 1], goal[b, 2], fallback[b, 0],
                                                 fallback[b, 1], fallback[b, 2], nx, ny, nz, rows[k], table, margin)
            if blocked:  # the goal is behind o: turn the part of v that heads back along −t
                along = vx * tx + vy * ty + vz * tz
                if along < 0.0:
                    vx -= 2.0 * along * tx
                    vy -= 2.0 * along * ty
                    vz -= 2.0 * along * tz
            vx += give * tx
            vy += give * ty
            vz += give * tz
        for _sweep in range(2):  # the floors again: a later tangent may head into an earlier surface
            for k in range(active):
                normal_speed = vx * normals[k, 0] + vy * normals[k, 1] + vz * normals[k, 2]
                if normal_speed < floors[k]:
                    lift = floors[k] - normal_speed
                    vx += lift * normals[k, 0]
                    vy += lift * normals[k, 1]
                    vz += lift * normals[k, 2]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > v_max:  # SPEC §4.5 clip, the same operations as combination.clip_speed
            scale = v_max / speed
            vx *= scale
            vy *= scale
            vz *= scale
        out[b, 0] = vx
        out[b, 1] = vy
        out[b, 2] = vz
    return out


def avoid_obstacles(velocity: np.ndarray, position: np.ndarray, goal: np.ndarray, fallback: np.ndarray,
                    obstacles: Obstacles, *, sensing_range: float = 10.0, body_radius: float = 0.3,
                    influence: float = 4.0, gain: float = 1.5, horizon: float = 1.0, standoff: float = 1.0,
                    v_max: float = 2.0, distance_noise: np.ndarray | None = None) -> np.ndarray:
    """Obstacle avoidance after the separation guard, SPEC §8.2 as revised here; (B, 3) -> (B, 3).

    ``velocity`` is the command after §4.5b, ``goal`` where the agent wants to go (w^f_k), ``fallback`` the
    tangent hint when the goal gives none (e2 of §4.2). Obstacle o is *active* for agent k when it is sensed,
    φ_o(x_k) ≤ R_o, and c_o = φ_o(x_k) − r_b < d_o; with n_o = n_o(x_k) and s_o = clip(1 − c_o/d_o, 0, 1), the
    active obstacles are taken from the farthest to the nearest:

    1. **floor** (replaces the repulsion k_o(d_o/d̂ − 1) n_o(x̂)): the predicted clearance stays above the
       standoff c_min, c_o + τ_o v·n_o ≥ c_min, i.e. v·n_o ≥ ℓ_o = (c_min − c_o)/τ_o; inside the standoff
       ℓ_o = k_o (c_min − c_o) > 0 pushes out. (φ_o is convex, so φ_o(x + τ_o v) ≥ c_o + r_b + τ_o v·n_o: the
       linear prediction is a lower bound of the spec's φ_o(x̂).)
    2. **slide** (spec step 2): v·n_o ≥ −(1 − s_o)·max(−v·n_o, 0), i.e. the fraction s_o of the inward normal
       component is removed. Together: if v·n_o < max(step 2's bound, ℓ_o) the normal component is raised to
       it, and the inward speed removed (not the outward push) is given back along the tangent t_o.
    3. **tangent** t_o: goal visible past o (the segment x→g misses o): the unit projection of g − x on the
       plane ⟂ n_o (spec), else of the fallback. Goal hidden by o: a box is passed over the edge of the face
       in front with the shortest path x → e1 → (e2 →) g (e1 = x moved along an in-plane axis to m = d_o
       beyond an edge, e2 past the far face), a cylinder around its mantle (or over a cap, whichever is
       shorter), a sphere by the goal projection; and the component of v along −t_o is turned to +t_o.
    4. the floors of every active obstacle are enforced twice more (a later tangent may head into an earlier
       surface); 5. clip to v_max (spec step 3).

    What changed against the §8.2 draft (kept as :func:`avoid_obstacles_draft`), each forced by the
    closed-loop harness of ``test/test_obstacles.py`` (kinematic points, Δt = 0.2 s, v_max = 2 m/s, command
    (g − x)/max(‖g − x‖, 5 m) at 1 m/s, goal 80 m away):

    a. repulsion → floor. The draft's repulsion balances a 1 m/s command head-on at d̂ = 2.4 m, so after
       its step 1 v·n ≈ 0 and step 2 has nothing left to give back: in front of a 40 m wall face, a wall with
       an 8 m gap and a box corner the point stopped at 3.4 m clearance, speed 0, for all 600 s; in the
       25-cylinder stand it stopped at x = 21.6 m, 3.4 m from a pillar; a sphere straight ahead took 133 s
       instead of 85 s (speed down to 0.008 m/s). Giving back the speed the repulsion removed as well took
       the stand's point to x = 43 m, where it stopped in front of a 3.4 m gap: the two pillars' repulsions
       summed to 1.3 m/s backwards (any position-based repulsion has this minimum at a narrow passage). The
       floor limits the approach speed and never pushes back outside the standoff.
    b. the speed given back is the inward speed removed by both bounds, so a 1 m/s command into a wall
       becomes ≈ 1 m/s along it.
    c. exits for a hidden goal. On a flat face the goal projection points at the goal's foot and flips sign
       there: 0.56 m/s back and forth at y = 0 in front of the wall. Exit costs over one leg (x → e1 → g)
       made the point shuttle at the far corner of a wall 10 m in front of the goal (the wall still hides g
       from e1) — hence the second leg e2.
    d. −t_o → +t_o while hidden: with a goal 10 m behind a 40 m face the point stopped at y = −13.7 m, where
       the command's pull towards the goal's foot equals the speed given back.
    e. cylinders go round horizontally: on the (vertically flat) mantle the goal projection is vertical when
       the point is straight in front at another height: 3828 reversals in 800 s, up and down at the goal's
       height.
    f. step 4 enforces the floors only, not the slide bounds: a bound frozen at v·n ≥ 0 for a second pillar
       the point was not approaching ate the first pillar's tangent (0.02 m/s for 64 s in a stand).

    With the rule as built, 130 harness runs (12 stands, walls with gaps at ±8/±14 m, faces 20–74 m out,
    spheres, cylinders and cubes head-on at three heights, caps from above, mixed 3-D fields; 1 and 2 m/s)
    reached the goal with clearance ≥ c_min, no velocity reversal and no stall; the tests keep a subset.
    Limits: a passage narrower than 2(r_b + c_min) = 2.6 m that the goal line runs through traps the point
    (neither side hides the goal; 1.0 m between two pillars: stuck in front); between 2 r_b and 2.6 m it
    passes with jitter (2.0 m: 17 reversals, clearance 0.64 m).

    Rows with no active obstacle are returned bit-identical (then clipped like ``combination.clip_speed``).
    ``distance_noise`` (B, O), if given, is added to every φ_o(x_k) (range noise σ_o of the SENSOR stream).
    Deterministic; compiled per agent with numba.
    """
    position = np.ascontiguousarray(np.asarray(position, dtype=float).reshape(-1, 3))
    shape = position.shape
    batch = shape[0]

    def rows(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(array, dtype=float), shape))

    if distance_noise is None:
        noise = np.zeros((0, len(obstacles)))
    else:
        noise = np.ascontiguousarray(np.broadcast_to(np.asarray(distance_noise, dtype=float),
                                                     (batch, len(obstacles))))
    return _avoid_kernel(rows(velocity), position, rows(goal), rows(fallback), _table(obstacles), noise,
                         float(sensing_range), float(body_radius), float(influence), float(gain), float(horizon),
                         float(standoff), float(influence), float(v_max))


def avoid_obstacles_draft(velocity: np.ndarray, position: np.ndarray, goal: np.ndarray, fallback: np.ndarray,
                          obstacles: Obstacles, *, sensing_range: float = 10.0, body_radius: float = 0.3,
                          influence: float = 4.0, gain: float = 1.5, horizon: float = 1.0,
                          v_max: float = 2.0) -> np.ndarray:
    """The SPEC §8.2 avoidance rule as first written (NumPy, for comparison; it stalls, see avoid_obstacles).

    x̂ = x + τ_o v, d̂ = max(φ_o(x̂) − r_b, 0.05); (1) v += k_o (d_o/d̂ − 1) n_o(x̂) for every sensed o with
    d̂ < d_o; (2) per sensed o in row order, with c = φ_o(x) − r_b and v·n_o(x) < 0: remove the fraction
    s = clip(1 − c/d_o, 0, 1) of the inward normal component and add the removed speed along the unit
    projection of (g − x) (else of the fallback) on the plane ⟂ n_o(x); (3) clip to v_max.
    """
    velocity = np.array(np.broadcast_to(np.asarray(velocity, dtype=float), np.shape(position)), dtype=float)
    position = np.asarray(position, dtype=float)
    goal = np.broadcast_to(np.asarray(goal, dtype=float), position.shape)
    fallback = np.broadcast_to(np.asarray(fallback, dtype=float), position.shape)
    if len(obstacles) == 0:
        return clip_speed(velocity, v_max)
    phi, normal = distance_and_normal(position, obstacles)
    phi_hat, normal_hat = distance_and_normal(position + horizon * velocity, obstacles)
    sensed = phi <= sensing_range
    d_hat = np.maximum(phi_hat - body_radius, MIN_PREDICTED_CLEARANCE)
    push = np.where(sensed & (d_hat < influence), gain * (influence / d_hat - 1.0), 0.0)
    v = velocity + (push[..., None] * normal_hat).sum(axis=1)
    for o in range(len(obstacles)):
        n = normal[:, o]
        inward = np.einsum("bi,bi->b", v, n)
        share = np.clip(1.0 - (phi[:, o] - body_radius) / influence, 0.0, 1.0)
        apply = sensed[:, o] & (inward < 0.0)
        tangent = _unit_rows(_on_plane(goal - position, n))
        missing = np.linalg.norm(tangent, axis=1) == 0.0
        tangent[missing] = _unit_rows(_on_plane(fallback, n))[missing]
        removed = np.where(apply, share * inward, 0.0)[:, None]
        v = v - removed * n - removed * tangent
    return clip_speed(v, v_max)


def _on_plane(w: np.ndarray, n: np.ndarray) -> np.ndarray:
    return w - np.einsum("bi,bi->b", w, n)[:, None] * n


def _unit_rows(w: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(w, axis=1, keepdims=True)
    return np.where(norm > 1e-9, w / np.where(norm > 0.0, norm, 1.0), 0.0)


# ----------------------------------------------------------------------------------------------------------
# Config encoding (ROS parameter files hold scalars and arrays of primitives: one mapping per obstacle)

_KEYS = {"sphere": ("center", "radius"), "cylinder": ("center", "radius", "z_min", "z_max"), "box": ("min", "max")}
_VECTOR_LENGTH = {("sphere", "center"): 3, ("cylinder", "center"): 2, ("box", "min"): 3, ("box", "max"): 3}
SHAPE_KEYS, SHAPE_VECTOR_LENGTH = _KEYS, _VECTOR_LENGTH  # each shape's keys and vector lengths (the nodes declare them)


def _config_number(field: str, value: Any, item: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, f"{item}expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(float(value)):
        raise ConfigError(field, f"{item}must be finite, got {value!r}")
    return float(value)


def _config_vector(field: str, value: Any, length: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(field, f"expected a list of {length} numbers, got {type(value).__name__} {value!r}")
    if len(value) != length:
        raise ConfigError(field, f"expected {length} numbers, got {len(value)}: {list(value)!r}")
    return tuple(_config_number(field, item, f"item {i}: ") for i, item in enumerate(value))


def _config_entry(name: str, entry: Any, prefix: str) -> Obstacles:
    """One obstacle from its mapping {shape: ..., ...}; errors name ``prefix.name.key``."""
    where = f"{prefix}.{name}"
    if not isinstance(entry, Mapping):
        raise ConfigError(where, f"expected a mapping {{shape: sphere | cylinder | box, ...}}, "
                                 f"got {type(entry).__name__} {entry!r}")
    shape = entry.get("shape")
    if shape is None:
        raise ConfigError(f"{where}.shape", f"missing; one of {', '.join(SHAPES)}")
    if shape not in _KEYS:
        raise ConfigError(f"{where}.shape", f"unknown shape {shape!r}; one of {', '.join(SHAPES)}")
    keys = _KEYS[shape]
    for key in entry:
        if key != "shape" and key not in keys:
            raise ConfigError(f"{where}.{key}", f"unknown key for a {shape} (its keys: shape, {', '.join(keys)})")
    for key in keys:
        if key not in entry:
            raise ConfigError(f"{where}.{key}", f"missing (a {shape} needs shape, {', '.join(keys)})")
    values = {key: (_config_vector(f"{where}.{key}", entry[key], _VECTOR_LENGTH[shape, key])
                    if (shape, key) in _VECTOR_LENGTH else _config_number(f"{where}.{key}", entry[key]))
              for key in keys}
    if "radius" in values and values["radius"] <= 0.0:
        raise ConfigError(f"{where}.radius", f"must be > 0, got {values['radius']!r}")
    if shape == "sphere":
        return sphere(name, values["center"], values["radius"])
    if shape == "cylinder":
        if values["z_min"] >= values["z_max"]:
            raise ConfigError(f"{where}.z_max", f"must exceed z_min = {values['z_min']!r}, got {values['z_max']!r}")
        return cylinder(name, values["center"], values["radius"], values["z_min"], values["z_max"])
    for axis, (low, high) in enumerate(zip(values["min"], values["max"], strict=True)):
        if low >= high:
            raise ConfigError(f"{where}.max", f"max[{axis}] = {high!r} must exceed min[{axis}] = {low!r}")
    return box(name, values["min"], values["max"])


def obstacles_from_config(tree: Mapping[str, Any] | None, prefix: str = CONFIG_PREFIX) -> Obstacles:
    """The obstacles of the ``world.obstacles`` tree, SPEC §8.2; every error is a ConfigError naming its entry.

    Form (inside ``/**: ros__parameters:``)::

        world:
          obstacles:
            names: [pillar_a, ball, wall_left]   # every entry below is listed here, in this order
            pillar_a: {shape: cylinder, center: [20.0, 25.0], radius: 1.5, z_min: -100.0, z_max: 100.0}
            ball: {shape: sphere, center: [30.0, 30.0, 30.0], radius: 3.0}
            wall_left: {shape: box, min: [0.0, 40.0, -50.0], max: [40.0, 41.0, 100.0]}

    ``None`` or an empty mapping is no obstacles. Names are identifiers ([A-Za-z][A-Za-z0-9_]*, not
    ``names``), so each entry is a plain ROS parameter prefix ``world.obstacles.<name>.<key>``.
    """
    names = listed_names(tree, prefix, "obstacle", "shape: ...")
    if names is None:
        return Obstacles.empty()
    check_listed_names(tree, names, prefix, "obstacle", ("names",))
    for name in names:
        if name not in tree:
            raise ConfigError(f"{prefix}.{name}", "listed in names but has no entry")
    return combine(*(_config_entry(name, tree[name], prefix) for name in names))


def obstacles_to_config(obstacles: Obstacles) -> dict[str, Any]:
    """The ``world.obstacles`` tree of :func:`obstacles_from_config` (plain floats and lists; round-trips)."""
    tree: dict[str, Any] = {"names": list(obstacles.names)}
    for row, name in enumerate(obstacles.names):
        kind = int(obstacles.kind[row])
        if kind == SPHERE:
            tree[name] = {"shape": "sphere", "center": [float(v) for v in obstacles.center[row]],
                          "radius": float(obstacles.radius[row])}
        elif kind == CYLINDER:
            tree[name] = {"shape": "cylinder", "center": [float(v) for v in obstacles.center[row, :2]],
                          "radius": float(obstacles.radius[row]), "z_min": float(obstacles.lo[row, 2]),
                          "z_max": float(obstacles.hi[row, 2])}
        else:
            tree[name] = {"shape": "box", "min": [float(v) for v in obstacles.lo[row]],
                          "max": [float(v) for v in obstacles.hi[row]]}
    return tree


def check_clear_of(obstacles: Obstacles, points: np.ndarray, margin: float, what: str,
                   prefix: str = CONFIG_PREFIX) -> None:
    """Raise ConfigError(``prefix.<name>``) if any point has φ_o ≤ margin, SPEC §8.2 validation.

    SPEC: every start position and the target at φ_o > r_b + 1 m. The first obstacle (row order) with an
    offending point is named, with its closest such point (index when several points are given).
    """
    points = _points(points)
    if len(obstacles) == 0 or points.shape[0] == 0:
        return
    phi = signed_distance(points, obstacles)
    bad = phi <= margin
    if not bad.any():
        return
    row = int(np.flatnonzero(bad.any(axis=0))[0])
    index = int(np.argmin(np.where(bad[:, row], phi[:, row], np.inf)))
    x, y, z = points[index]
    label = what if points.shape[0] == 1 else f"{what}[{index}]"
    raise ConfigError(f"{prefix}.{obstacles.names[row]}",
                      f"the {obstacles.shape_name(row)}'s surface is {phi[index, row]:.3f} m from {label} "
                      f"({x:.3f}, {y:.3f}, {z:.3f}): within {margin:g} m of {what}")
