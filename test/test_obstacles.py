"""Obstacles, SPEC §8.2: signed distances and normals, line of sight, avoidance in closed loop, config, generator.

The compiled kernels are checked against the plain NumPy oracles kept here (``_sdf_oracle``,
``_normal_oracle``, ``_segment_oracle``, ``_avoid_oracle``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from fishuav_dynamics.core.paramspec import ConfigError, read_ros_params_yaml
from fishuav_swarm import obstacle_layout
from fishuav_swarm.core import obstacles as ob
from fishuav_swarm.core.frame import heading_vector, local_frame

R_B = 0.3
D_O = 4.0
C_MIN = 1.0
V_MAX = 2.0
DT = 0.2


# --- NumPy oracles ---------------------------------------------------------------------------------------

def _sdf_oracle(points: np.ndarray, obstacles: ob.Obstacles) -> np.ndarray:
    """φ (P, O) by the textbook formulas, vectorised over points."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.empty((len(points), len(obstacles)))
    for o in range(len(obstacles)):
        kind, center, radius = obstacles.kind[o], obstacles.center[o], obstacles.radius[o]
        lo, hi = obstacles.lo[o], obstacles.hi[o]
        if kind == ob.SPHERE:
            out[:, o] = np.linalg.norm(points - center, axis=1) - radius
        elif kind == ob.CYLINDER:
            dr = np.hypot(points[:, 0] - center[0], points[:, 1] - center[1]) - radius
            dz = np.maximum(lo[2] - points[:, 2], points[:, 2] - hi[2])
            out[:, o] = (np.minimum(np.maximum(dr, dz), 0.0)
                         + np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)))
        else:
            q = np.maximum(lo - points, points - hi)
            out[:, o] = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return out


def _normal_oracle(points: np.ndarray, obstacles: ob.Obstacles) -> np.ndarray:
    """n = ∇φ (P, O, 3) by the formulas, with the module's choices where ∇φ is undefined."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.empty((len(points), len(obstacles), 3))
    for p, x in enumerate(points):
        for o in range(len(obstacles)):
            kind, center, radius = obstacles.kind[o], obstacles.center[o], obstacles.radius[o]
            lo, hi = obstacles.lo[o], obstacles.hi[o]
            if kind == ob.SPHERE:
                d = x - center
                rho = np.linalg.norm(d)
                out[p, o] = d / rho if rho > 0 else (0.0, 0.0, 1.0)
            elif kind == ob.CYLINDER:
                w = x[:2] - center[:2]
                rho = np.linalg.norm(w)
                u = np.append(w / rho if rho > 0 else (1.0, 0.0), 0.0)
                dr = rho - radius
                zs = 1.0 if x[2] - hi[2] >= lo[2] - x[2] else -1.0
                dz = max(lo[2] - x[2], x[2] - hi[2])
                up = np.array([0.0, 0.0, zs])
                if dr > 0 and dz > 0:
                    out[p, o] = (dr * u + dz * up) / math.hypot(dr, dz)
                elif dr > 0 or (dz <= 0 and dr >= dz):
                    out[p, o] = u
                else:
                    out[p, o] = up
            else:
                q = np.maximum(lo - x, x - hi)
                sign = np.where(x - hi >= lo - x, 1.0, -1.0)
                positive = np.maximum(q, 0.0)
                if positive.any():
                    out[p, o] = sign * positive / np.linalg.norm(positive)
                else:
                    axis = int(np.argmax(q))
                    out[p, o] = 0.0
                    out[p, o, axis] = sign[axis]
    return out


def _segment_oracle(a: np.ndarray, b: np.ndarray, obstacles: ob.Obstacles,
                    samples: int = 2001) -> tuple[np.ndarray, np.ndarray]:
    """(blocked, margin): dense sampling of each segment; margin = |min φ| along it (small = ambiguous)."""
    t = np.linspace(0.0, 1.0, samples)
    points = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    low = _sdf_oracle(points, obstacles).min(axis=1).reshape(len(a), samples).min(axis=1)
    return low <= 0.0, np.abs(low)


def _unit(w: np.ndarray) -> np.ndarray:
    return w / np.linalg.norm(w)


def _on_plane(w: np.ndarray, n: np.ndarray) -> np.ndarray:
    return w - (w @ n) * n


def _plane_unit(w: np.ndarray, n: np.ndarray, scale: float) -> np.ndarray | None:
    t = _on_plane(w, n)
    return _unit(t) if np.linalg.norm(t) > 1e-6 * scale else None


def _one(obstacles: ob.Obstacles, o: int) -> ob.Obstacles:
    return ob.Obstacles((obstacles.names[o],), obstacles.kind[o:o + 1], obstacles.center[o:o + 1],
                        obstacles.radius[o:o + 1], obstacles.lo[o:o + 1], obstacles.hi[o:o + 1])


def _hides(obstacles: ob.Obstacles, o: int, a: np.ndarray, b: np.ndarray) -> bool:
    return bool(ob.segment_blocked(a[None], b[None], _one(obstacles, o))[0])


def _exit_cost(obstacles, o, x, e1, e2, g) -> float:
    if _hides(obstacles, o, e1, g):
        return np.linalg.norm(e1 - x) + np.linalg.norm(e2 - e1) + np.linalg.norm(g - e2)
    return np.linalg.norm(e1 - x) + np.linalg.norm(g - e1)


def _tangent_oracle(obstacles, o, x, g, f, n, margin) -> tuple[bool, np.ndarray]:
    """The module's tangent rule (see avoid_obstacles' docstring), written out."""
    scale = max(np.linalg.norm(g - x), 1.0)
    blocked = _hides(obstacles, o, x, g)
    kind, lo, hi = obstacles.kind[o], obstacles.lo[o], obstacles.hi[o]
    if blocked and kind == ob.BOX:
        q = np.maximum(lo - x, x - hi)
        face = int(np.argmax(q))
        far = hi[face] + margin if x[face] < 0.5 * (lo[face] + hi[face]) else lo[face] - margin
        best, choice = np.inf, None
        for axis in range(3):
            if axis == face:
                continue
            for edge in (min(x[axis], lo[axis] - margin), max(x[axis], hi[axis] + margin)):
                e1 = x.copy()
                e1[axis] = edge
                e2 = e1.copy()
                e2[face] = far
                cost = _exit_cost(obstacles, o, x, e1, e2, g)
                if cost < best * (1 - 1e-12):
                    best, choice = cost, (e1, e2)
        for e in choice:
            t = _plane_unit(e - x, n, 1.0)
            if t is not None:
                return True, t
    elif blocked and kind == ob.CYLINDER:
        c, radius = obstacles.center[o], obstacles.radius[o]
        w = np.array([x[0] - c[0], x[1] - c[1], 0.0])
        rho = np.linalg.norm(w)
        if rho > 0:
            u = w / rho
        else:
            fh = np.array([f[0], f[1], 0.0])
            u = fh / np.linalg.norm(fh) if np.linalg.norm(fh) > 1e-9 else np.array([1.0, 0.0, 0.0])
        t = None
        if rho > radius:
            h = _unit(np.array([-n[1], n[0], 0.0]))
            along = (g - x) @ h
            if abs(along) <= 1e-9 * scale:
                along = f @ h
            sign = 1.0 if along >= 0 else -1.0
            around = np.array([c[0], c[1], x[2]]) + (radius + margin) * sign * h
            best, t = np.linalg.norm(around - x) + np.linalg.norm(g - around), sign * h
            for zc in (hi[2] + margin, lo[2] - margin):
                e1 = np.array([x[0], x[1], zc])
                e2 = np.array([c[0] - (radius + margin) * u[0], c[1] - (radius + margin) * u[1], zc])
                cost = _exit_cost(obstacles, o, x, e1, e2, g)
                if cost < best * (1 - 1e-12):
                    best, t = cost, _plane_unit(e1 - x, n, 1.0)
        else:
            far = lo[2] - margin if x[2] >= 0.5 * (lo[2] + hi[2]) else hi[2] + margin
            best = np.inf
            for step in (radius + margin - rho, -(radius + margin + rho)):
                e1 = x + step * u
                cost = _exit_cost(obstacles, o, x, e1, np.array([e1[0], e1[1], far]), g)
                if cost < best * (1 - 1e-12):
                    best, exit_point = cost, e1
            t = _plane_unit(exit_point - x, n, 1.0)
        if t is not None:
            return True, t
    for w, s in ((g - x, scale), (f, 1.0)):
        t = _plane_unit(w, n, s)
        if t is not None:
            return blocked, t
    spare = np.array([-n[1], n[0], 0.0]) if abs(n[2]) < 0.9 else np.array([0.0, -n[2], n[1]])
    return blocked, _plane_unit(spare, n, 1.0)


def _avoid_oracle(velocity, position, goal, fallback, obstacles, *, sensing_range=10.0, body_radius=R_B,
                  influence=D_O, gain=1.5, horizon=1.0, standoff=C_MIN, v_max=V_MAX) -> np.ndarray:
    """avoid_obstacles written out per agent with NumPy (same steps, same order)."""
    out = np.empty_like(np.asarray(velocity, dtype=float))
    phi_all, normal_all = _sdf_oracle(position, obstacles), _normal_oracle(position, obstacles)
    for b in range(len(position)):
        x, g, f = position[b], goal[b], fallback[b]
        v = np.array(velocity[b], dtype=float)
        phi = phi_all[b]
        active = [o for o in range(len(obstacles)) if phi[o] <= sensing_range and phi[o] - body_radius < influence]
        active.sort(key=lambda o: -phi[o])  # stable: ties stay in row order
        floors = {}
        for o in active:
            n = normal_all[b, o]
            clear = phi[o] - body_radius
            share = min(max(1 - clear / influence, 0.0), 1.0)
            floors[o] = (standoff - clear) / horizon if clear >= standoff else gain * (standoff - clear)
            vn = v @ n
            inward = max(-vn, 0.0)
            bound = max(-(1 - share) * inward, floors[o])
            if vn >= bound:
                continue
            v = v + (bound - vn) * n
            blocked, t = _tangent_oracle(obstacles, o, x, g, f, n, influence)
            if blocked and v @ t < 0:
                v = v - 2 * (v @ t) * t
            v = v + min(bound - vn, inward) * t
        for _ in range(2):
            for o in active:
                vn = v @ normal_all[b, o]
                if vn < floors[o]:
                    v = v + (floors[o] - vn) * normal_all[b, o]
        speed = np.linalg.norm(v)
        out[b] = v * (v_max / speed) if speed > v_max else v
    return out


def _mixed(seed: int, count: int = 12, spread: float = 12.0) -> ob.Obstacles:
    """A random mixture of spheres, short and tall cylinders and boxes."""
    rng = np.random.default_rng(seed)
    parts = []
    for i in range(count):
        c = rng.uniform(-spread, spread, 3)
        kind = i % 3
        if kind == 0:
            parts.append(ob.sphere(f"s{i}", c, rng.uniform(0.5, 3.0)))
        elif kind == 1:
            parts.append(ob.cylinder(f"c{i}", c[:2], rng.uniform(0.5, 2.5), c[2] - rng.uniform(0.5, 4),
                                     c[2] + rng.uniform(0.5, 4)))
        else:
            h = rng.uniform(0.3, 4.0, 3)
            parts.append(ob.box(f"b{i}", c - h, c + h))
    return ob.combine(*parts)


# --- signed distance and normals -------------------------------------------------------------------------

SPHERE = ob.sphere("ball", (1.0, 2.0, 3.0), 2.0)
CYLINDER = ob.cylinder("post", (0.0, 0.0), 1.0, 0.0, 2.0)
BOX = ob.box("crate", (0.0, 0.0, 0.0), (2.0, 4.0, 6.0))
S2 = math.sqrt(2.0)
KNOWN = [  # obstacle, point, φ, n
    (SPHERE, (1, 2, 3), -2.0, (0, 0, 1)),  # centre: fixed +z
    (SPHERE, (1, 2, 6), 1.0, (0, 0, 1)),
    (SPHERE, (4, 2, 3), 1.0, (1, 0, 0)),
    (SPHERE, (1, 2, 4), -1.0, (0, 0, 1)),
    (SPHERE, (1, 0, 3), 0.0, (0, -1, 0)),
    (CYLINDER, (3, 0, 1), 2.0, (1, 0, 0)),  # side
    (CYLINDER, (0, -4, 1.5), 3.0, (0, -1, 0)),
    (CYLINDER, (0, 0, 5), 3.0, (0, 0, 1)),  # top cap, on the axis
    (CYLINDER, (0.5, 0, -1), 1.0, (0, 0, -1)),  # bottom cap
    (CYLINDER, (4, 0, 6), 5.0, (0.6, 0, 0.8)),  # rim: (3, 4, 5)
    (CYLINDER, (0, -4, -4), 5.0, (0, -0.6, -0.8)),
    (CYLINDER, (0.5, 0, 1), -0.5, (1, 0, 0)),  # inside, nearer the side
    (CYLINDER, (0, 0.1, 0.2), -0.2, (0, 0, -1)),  # inside, nearer the bottom cap
    (CYLINDER, (0, 0, 1), -1.0, (1, 0, 0)),  # axis, side and caps tie: radial, +x
    (CYLINDER, (1, 0, 1), 0.0, (1, 0, 0)),  # on the side
    (CYLINDER, (1, 0, 2), 0.0, (1, 0, 0)),  # on the rim edge
    (BOX, (3, 2, 3), 1.0, (1, 0, 0)),  # face
    (BOX, (1, 2, -2), 2.0, (0, 0, -1)),
    (BOX, (-1, -1, 3), S2, (-1 / S2, -1 / S2, 0)),  # edge
    (BOX, (3, 5, 7), math.sqrt(3.0), (1 / math.sqrt(3), 1 / math.sqrt(3), 1 / math.sqrt(3))),  # corner
    (BOX, (1, 2, 3), -1.0, (1, 0, 0)),  # centre: the x faces tie, + side
    (BOX, (0.5, 2, 3), -0.5, (-1, 0, 0)),
    (BOX, (1, 3.8, 3), -0.2, (0, 1, 0)),
    (BOX, (2, 2, 3), 0.0, (1, 0, 0)),  # on a face
]


@pytest.mark.parametrize(("obstacle", "point", "phi", "normal"), KNOWN)
def test_signed_distance_and_normal_on_known_points(obstacle, point, phi, normal):
    d, n = ob.distance_and_normal(np.array([point], dtype=float), obstacle)
    assert d[0, 0] == pytest.approx(phi, abs=1e-12)
    np.testing.assert_allclose(n[0, 0], normal, atol=1e-12)
    assert ob.signed_distance(np.array([point], dtype=float), obstacle)[0, 0] == d[0, 0]
    np.testing.assert_array_equal(ob.outward_normal(np.array([point], dtype=float), obstacle), n)


def test_kernels_equal_the_numpy_oracles():
    obstacles = _mixed(0, count=15)
    points = np.random.default_rng(1).uniform(-16, 16, (400, 3))
    phi, normal = ob.distance_and_normal(points, obstacles)
    np.testing.assert_allclose(phi, _sdf_oracle(points, obstacles), rtol=0, atol=1e-12)
    np.testing.assert_allclose(normal, _normal_oracle(points, obstacles), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=2), 1.0, atol=1e-12)
    assert (phi < 0).any() and (phi > 0).any()
    row, distance, nearest_normal = ob.nearest(points, obstacles, sensing_range=3.0)
    expected = np.where(phi.min(axis=1) <= 3.0, phi.argmin(axis=1), -1)
    np.testing.assert_array_equal(row, expected)
    hit = row >= 0
    np.testing.assert_array_equal(distance[hit], phi.min(axis=1)[hit])
    assert np.all(np.isinf(distance[~hit])) and np.all(nearest_normal[~hit] == 0.0)
    np.testing.assert_array_equal(nearest_normal[hit], normal[hit, row[hit]])
    np.testing.assert_allclose(ob.clearance(points, obstacles, R_B), phi.min(axis=1) - R_B, atol=1e-12)
    np.testing.assert_array_equal(ob.collisions(points, obstacles, R_B), phi.min(axis=1) < R_B)


def _away_from_kinks(points: np.ndarray, obstacles: ob.Obstacles, o: int, gap: float) -> np.ndarray:
    """Points where φ_o is smooth: outside, or inside farther than ``gap`` from the medial surface."""
    x = points
    kind, center, radius, lo, hi = (obstacles.kind[o], obstacles.center[o], obstacles.radius[o],
                                    obstacles.lo[o], obstacles.hi[o])
    phi = _sdf_oracle(points, _one(obstacles, o))[:, 0]
    if kind == ob.SPHERE:
        inside_ok = np.linalg.norm(x - center, axis=1) > gap
    elif kind == ob.CYLINDER:
        rho = np.hypot(x[:, 0] - center[0], x[:, 1] - center[1])
        dz = np.maximum(lo[2] - x[:, 2], x[:, 2] - hi[2])
        mid = 0.5 * (lo[2] + hi[2])
        inside_ok = (np.abs(rho - radius - dz) > gap) & (rho > gap) & (np.abs(x[:, 2] - mid) > gap)
    else:
        q = np.sort(np.maximum(lo - x, x - hi), axis=1)
        mid = 0.5 * (lo + hi)
        inside_ok = (q[:, 2] - q[:, 1] > gap) & np.all(np.abs(x - mid) > gap, axis=1)
    return (phi > gap) | ((phi < -gap) & inside_ok)


def test_normal_is_the_central_difference_gradient_away_from_kinks():
    obstacles = _mixed(2, count=9, spread=4.0)
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(-8, 8, (3000, 3))]
                            + [rng.uniform(lo, hi, (200, 3)) for lo, hi in zip(*obstacles.bounds, strict=True)])
    h = 1e-5
    normal = ob.outward_normal(points, obstacles)
    checked = 0
    for o in range(len(obstacles)):
        keep = _away_from_kinks(points, obstacles, o, gap=1e-2)
        gradient = np.stack([(ob.signed_distance(points[keep] + h * e, obstacles)[:, o]
                              - ob.signed_distance(points[keep] - h * e, obstacles)[:, o]) / (2 * h)
                             for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(normal[keep, o], gradient, atol=1e-5)
        checked += int(keep.sum())
        inside = keep & (ob.signed_distance(points, obstacles)[:, o] < 0)
        assert inside.any(), f"no interior point checked for {obstacles.names[o]}"
    assert checked > 20000


def test_degenerate_gradients_get_fixed_unit_normals():
    points = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0], [0.0, 0.0, 50.0], [1.0, 2.0, 3.0]])
    obstacles = ob.combine(SPHERE, CYLINDER, BOX)
    n = ob.outward_normal(points, obstacles)
    np.testing.assert_allclose(np.linalg.norm(n, axis=2), 1.0, atol=1e-15)
    np.testing.assert_array_equal(n[0, 0], (0, 0, 1))  # sphere centre
    np.testing.assert_array_equal(n[1, 1], (1, 0, 0))  # cylinder axis, inside
    np.testing.assert_array_equal(n[2, 1], (0, 0, 1))  # above the cap on the axis
    np.testing.assert_array_equal(n[3, 2], (1, 0, 0))  # box centre: x faces tie


def test_no_obstacles():
    points = np.zeros((4, 3))
    empty = ob.Obstacles.empty()
    assert len(empty) == 0 and ob.signed_distance(points, empty).shape == (4, 0)
    assert ob.outward_normal(points, empty).shape == (4, 0, 3)
    assert np.all(np.isinf(ob.clearance(points, empty, R_B))) and not ob.collisions(points, empty, R_B).any()
    assert not ob.segment_blocked(points, points + 1.0, empty).any()
    assert np.all(ob.nearest(points, empty)[0] == -1)
    v = np.array([[3.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0, 0, 0], [0, 0, -2.0]])
    out = ob.avoid_obstacles(v, points, points + 10.0, np.zeros((4, 3)), empty, v_max=V_MAX)
    np.testing.assert_array_equal(out, np.array([[2.0, 0, 0], [0.5, 0.5, 0], [0, 0, 0], [0, 0, -2.0]]))


def test_obstacles_container():
    obstacles = ob.combine(SPHERE, CYLINDER, BOX)
    assert len(obstacles) == 3 and obstacles.names == ("ball", "post", "crate")
    assert obstacles.index("post") == 1 and obstacles.shape_name(2) == "box"
    lo, hi = obstacles.bounds
    np.testing.assert_array_equal(lo, [[-1, 0, 1], [-1, -1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(hi, [[3, 4, 5], [1, 1, 2], [2, 4, 6]])
    assert not obstacles.center.flags.writeable
    with pytest.raises(ValueError, match="unique"):
        ob.combine(SPHERE, SPHERE)


# --- line of sight ---------------------------------------------------------------------------------------

def test_segment_blocked_on_known_segments():
    obstacles = ob.combine(SPHERE, CYLINDER, BOX)
    cases = [  # a, b, expected per obstacle
        ((-5, 2, 3), (5, 2, 3), (True, False, True)),
        ((-5, 4.01, 3), (5, 4.01, 3), (False, False, False)),  # passes 2.01 from the sphere centre
        ((-5, 4, 3), (5, 4, 3), (True, False, True)),  # touches the sphere and the box's y = 4 face
        ((0, 0, -5), (0, 0, 5), (False, True, True)),  # along the cylinder axis through both caps
        ((0, -0.5, 2.5), (0.5, -0.5, 4), (False, False, False)),  # above the cap, beside the box
        ((0.2, 0.2, 0.5), (0.3, 0.1, 1.5), (False, True, True)),  # entirely inside
        ((0.5, 0.5, 1.0), (0.5, 0.5, 1.0), (False, True, True)),  # a point inside
        ((5, 5, 5), (5, 5, 5), (False, False, False)),  # a point outside
        ((-1, -3.5, 2.5), (3, 0.5, 2.5), (False, False, False)),  # past the box edge, 0.5 m off
        ((-2, 2, 7), (4, 2, 7), (False, False, False)),  # parallel to the box's top face, above it
        ((-2, 2, 6), (4, 2, 6), (False, False, True)),  # in the box's top face plane
    ]
    a = np.array([c[0] for c in cases], dtype=float)
    b = np.array([c[1] for c in cases], dtype=float)
    np.testing.assert_array_equal(ob.segment_hits(a, b, obstacles), np.array([c[2] for c in cases]))
    np.testing.assert_array_equal(ob.segment_blocked(a, b, obstacles), [any(c[2]) for c in cases])


def test_segment_blocked_equals_a_dense_sampling_oracle():
    rng = np.random.default_rng(5)
    obstacles = _mixed(4, count=9, spread=6.0)
    a = rng.uniform(-10, 10, (400, 3))
    b = a + rng.normal(0, 6, (400, 3))
    exact = ob.segment_hits(a, b, obstacles)
    compared = 0
    for o in range(len(obstacles)):
        sampled, margin = _segment_oracle(a, b, _one(obstacles, o))
        step = np.linalg.norm(b - a, axis=1) / 2000
        clear = margin > step  # sampling decides only where it cannot miss a grazing contact
        np.testing.assert_array_equal(exact[clear, o], sampled[clear])
        compared += int(clear.sum())
    assert compared > 0.98 * len(a) * len(obstacles)
    assert exact.sum() > 40 and 0.1 < ob.segment_blocked(a, b, obstacles).mean() < 0.9


# --- avoidance: properties -------------------------------------------------------------------------------

def _random_situation(seed: int, batch: int = 300):
    rng = np.random.default_rng(seed)
    obstacles = _mixed(seed, count=10, spread=8.0)
    position = rng.uniform(-12, 12, (batch, 3))
    phi = ob.signed_distance(position, obstacles)
    position = position[phi.min(axis=1) > -0.2]  # a few barely inside
    velocity = rng.normal(0, 1.2, position.shape)
    goal = rng.uniform(-20, 20, position.shape)
    fallback = local_frame(heading_vector(velocity, velocity, position, goal))[:, :, 1]
    return obstacles, velocity, position, goal, fallback


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_avoidance_kernel_equals_the_numpy_oracle(seed):
    obstacles, velocity, position, goal, fallback = _random_situation(seed)
    out = ob.avoid_obstacles(velocity, position, goal, fallback, obstacles, v_max=V_MAX)
    expected = _avoid_oracle(velocity, position, goal, fallback, obstacles)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9)
    changed = np.any(out != velocity, axis=1)
    assert 0.2 < changed.mean() < 0.95


def test_far_obstacles_change_nothing_bit_for_bit():
    obstacles = _mixed(3, count=10, spread=8.0)
    rng = np.random.default_rng(8)
    position = rng.uniform(-60, 60, (4000, 3))
    clear = ob.clearance(position, obstacles, R_B)
    far = position[clear >= D_O][:500]
    velocity = rng.uniform(-1.15, 1.15, far.shape)  # ‖v‖ < 2 = v_max: the clip leaves it too
    goal = rng.uniform(-60, 60, far.shape)
    out = ob.avoid_obstacles(velocity, far, goal, np.zeros_like(far), obstacles, v_max=V_MAX)
    np.testing.assert_array_equal(out, velocity)
    # sensed but beyond d_o + r_b, or nearer but not sensed (R_o smaller): unchanged too
    near = position[(clear > 0.5) & (clear < 3.0)][:200]
    v_near = rng.uniform(-1.15, 1.15, near.shape)
    np.testing.assert_array_equal(
        ob.avoid_obstacles(v_near, near, near + 30.0, np.zeros_like(near), obstacles, sensing_range=0.4), v_near)
    noise = np.full((len(near), len(obstacles)), 50.0)  # range noise that puts every obstacle out of range
    np.testing.assert_array_equal(
        ob.avoid_obstacles(v_near, near, near + 30.0, np.zeros_like(near), obstacles, distance_noise=noise), v_near)
    np.testing.assert_array_equal(
        ob.avoid_obstacles(v_near, near, near + 30.0, np.zeros_like(near), obstacles,
                           distance_noise=np.zeros_like(noise)),
        ob.avoid_obstacles(v_near, near, near + 30.0, np.zeros_like(near), obstacles))


def test_speed_limit_and_clearance_floor():
    for seed in range(3):
        obstacles, velocity, position, goal, fallback = _random_situation(seed, batch=600)
        velocity = velocity * 3.0  # commands above v_max too
        out = ob.avoid_obstacles(velocity, position, goal, fallback, obstacles, v_max=V_MAX)
        assert np.all(np.linalg.norm(out, axis=1) <= V_MAX * (1 + 1e-12))
        # one obstacle at a time: the predicted clearance c + τ v·n stays ≥ c_min, and at or inside the
        # standoff nothing heads inwards (no inward normal component at contact)
        for o in range(len(obstacles)):
            single = _one(obstacles, o)
            out = ob.avoid_obstacles(velocity, position, goal, fallback, single, v_max=V_MAX)
            phi, n = ob.distance_and_normal(position, single)
            clear, normal_speed = phi[:, 0] - R_B, np.einsum("bi,bi->b", out, n[:, 0])
            beyond = (clear >= C_MIN) & (clear < D_O)
            assert np.all(clear[beyond] + normal_speed[beyond] >= C_MIN - 1e-9)
            assert np.all(normal_speed[clear < C_MIN] >= 0.0)


def test_avoidance_gives_the_removed_speed_back_along_the_surface():
    wall = ob.box("wall", (40, -20, -50), (41, 20, 100))
    position = np.array([[38.0, 0.0, 10.0], [38.0, 5.0, 10.0]])  # 1.7 m clearance, goal behind the wall
    velocity = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    out = ob.avoid_obstacles(velocity, position, [[80.0, 0, 10]] * 2, [[0, 1.0, 0]] * 2, wall, v_max=V_MAX)
    # c = 1.7 m, s = 1 − c/d_o = 0.575: the slide bound −(1 − s)·1 = −0.425 m/s is tighter than the floor
    # (c_min − c)/τ_o = −0.7 m/s, so 0.425 m/s stays normal and the 0.575 m/s removed goes along the wall,
    # towards the cheaper edge: a tie at y = 0 (the low side, first), +y from y = 5
    np.testing.assert_allclose(out, [[0.425, -0.575, 0.0], [0.425, 0.575, 0.0]], rtol=0, atol=1e-12)


# --- avoidance: closed loop ------------------------------------------------------------------------------

def _fly(obstacles, starts, goals, *, cruise=1.0, steps=1500, rule=ob.avoid_obstacles):
    """Kinematic points x += Δt v; command cruise·(g − x)/max(‖g − x‖, 5 m), then the avoidance rule."""
    x = np.array(starts, dtype=float)
    goals = np.array(goals, dtype=float)
    v_prev = np.zeros_like(x)
    reached = np.zeros(len(x), dtype=bool)
    reach_time = np.full(len(x), np.inf)
    min_clear = np.full(len(x), np.inf)
    reversals = np.zeros(len(x), dtype=int)
    slow = np.zeros(len(x), dtype=int)
    longest_slow = np.zeros(len(x), dtype=int)
    path = np.zeros(len(x))
    for step in range(steps):
        to_goal = goals - x
        distance = np.linalg.norm(to_goal, axis=1, keepdims=True)
        command = cruise * to_goal / np.maximum(distance, 5.0)
        e2 = local_frame(heading_vector(v_prev, np.zeros_like(x), x, goals))[:, :, 1]
        v = rule(command, x, goals, e2, obstacles, v_max=V_MAX)
        v[reached] = 0.0
        flying = ~reached
        reversals += flying & (np.einsum("bi,bi->b", v, v_prev) < 0.0)
        slow = np.where(flying & (distance[:, 0] > 5.0) & (np.linalg.norm(v, axis=1) < 0.1), slow + 1, 0)
        longest_slow = np.maximum(longest_slow, slow)
        path += DT * np.linalg.norm(v, axis=1)
        x = x + DT * v
        v_prev = v
        min_clear = np.minimum(min_clear, ob.clearance(x, obstacles, R_B))
        arrived = flying & (np.linalg.norm(goals - x, axis=1) < 1.0)
        reach_time[arrived] = (step + 1) * DT
        reached |= arrived
        if reached.all():
            break
    return {"reached": reached, "time": reach_time, "min_clear": min_clear, "reversals": reversals,
            "stall": longest_slow * DT, "path": path}


def _layout(tmp_path, argv):
    out = tmp_path / f"{argv[0]}.yaml"
    assert obstacle_layout.main([*argv, "--out", str(out)]) == 0
    return ob.obstacles_from_config(read_ros_params_yaml(out)["world"]["obstacles"])


def _harness_cases(tmp_path):
    forest = _layout(tmp_path, ["forest", "--count", "25", "--area", "20,-15,60,15", "--radius", "1.0,2.0",
                                "--z", "-100,100", "--min-gap", "3", "--keep-clear", "0,0,10,15",
                                "--keep-clear", "80,0,10,15", "--seed", "3"])
    wall_gap = _layout(tmp_path, ["wall", "--axis", "x", "--at", "40.5", "--span", "-20,20", "--gap-center", "8",
                                  "--gap", "8", "--thickness", "1", "--z", "-10,30"])
    face = ob.box("face", (40, -20, -10), (41, 20, 30))
    starts = [[0, 0, 10], [0, 2.5, 12], [0, -4, 8]]
    goals = [[80, 0, 10], [80, -1, 11], [80, 3, 9]]
    return {
        "forest": (forest, starts, goals),
        "wall_gap": (wall_gap, starts, goals),
        "sphere": (ob.sphere("ball", (40, 0, 10), 5.0), [[0, 0, 10], [0, 0.01, 10], [0, 0, 13]], [[80, 0, 10]] * 3),
        "goal_behind_face": (face, [[0, 0, 10], [20, 0.3, 10]], [[80, 0, 10], [60, 0.3, 10]]),
        "goal_just_behind_face": (ob.box("face", (70, -20, -50), (71, 20, 100)), [[0, 0, 10]], [[80, 0, 10]]),
        "box_corner": (ob.box("block", (30, -10, -50), (50, 1, 100)), [[0, 0, 10], [0, -0.5, 10]],
                       [[80, 0, 10], [80, -0.5, 10]]),
        "cylinder_head_on": (ob.cylinder("tower", (40, 0), 5.0, -100, 100), [[0, 0, 10], [0, 0, 12]],
                             [[80, 0, 10]] * 2),
    }


@pytest.mark.parametrize("cruise", [1.0, 2.0])
def test_closed_loop_reaches_the_goal_without_collision_stall_or_oscillation(tmp_path, cruise):
    cases = _harness_cases(tmp_path)
    assert len(cases["forest"][0]) >= 20
    for name, (obstacles, starts, goals) in cases.items():
        result = _fly(obstacles, starts, goals, cruise=cruise)
        straight = np.linalg.norm(np.subtract(goals, starts), axis=1)
        assert result["reached"].all(), (name, result)
        assert np.all(result["min_clear"] > 0.0), (name, result["min_clear"])  # 0 collisions
        assert np.all(result["min_clear"] >= C_MIN - 1e-6), (name, result["min_clear"])
        assert np.all(result["reversals"] == 0), (name, result["reversals"])
        assert np.all(result["stall"] <= 1.0), (name, result["stall"])
        # no wandering: round a 40 m face 19 m in front of it is 1.7 times the straight line, 10 m behind 1.4
        detour = {"goal_behind_face": 1.8, "goal_just_behind_face": 1.5}.get(name, 1.35)
        assert np.all(result["path"] < detour * straight), (name, result["path"])
        assert np.all(result["time"] < 1.1 * result["path"] / cruise + 8.0), (name, result["time"])


def test_the_gap_is_taken_when_it_is_the_short_way(tmp_path):
    wall_gap = _harness_cases(tmp_path)["wall_gap"][0]
    result = _fly(wall_gap, [[0, 0, 10]], [[80, 0, 10]], cruise=1.0)
    assert result["reached"].all() and result["path"][0] < 84.0  # the way round the 20 m end is ≥ 89 m


def test_the_draft_rule_stalls_in_front_of_a_wall():
    """Why avoid_obstacles is not the literal SPEC §8.2 draft (numbers quoted in its docstring)."""
    face = ob.box("face", (40, -20, -10), (41, 20, 30))
    result = _fly(face, [[0, 0, 10]], [[80, 0, 10]], cruise=1.0, steps=1000, rule=ob.avoid_obstacles_draft)
    assert not result["reached"].any() and result["stall"][0] > 150.0
    assert 3.3 < result["min_clear"][0] < 3.5  # stopped where the repulsion balances the 1 m/s command
    revised = _fly(face, [[0, 0, 10]], [[80, 0, 10]], cruise=1.0)
    assert revised["reached"].all() and revised["time"][0] < 110.0


# --- config ----------------------------------------------------------------------------------------------

PILLAR = {"shape": "cylinder", "center": [20.0, 25.0], "radius": 1.5, "z_min": -100.0, "z_max": 100.0}
BALL = {"shape": "sphere", "center": [30.0, 30.0, 30.0], "radius": 3.0}
WALL = {"shape": "box", "min": [0.0, 40.0, -50.0], "max": [40.0, 41.0, 100.0]}


def _tree(**entries):
    return {"names": list(entries), **entries}


def test_config_example_loads():
    obstacles = ob.obstacles_from_config(_tree(pillar_a=PILLAR, ball=BALL, wall_left=WALL))
    assert obstacles.names == ("pillar_a", "ball", "wall_left")
    np.testing.assert_array_equal(obstacles.kind, [ob.CYLINDER, ob.SPHERE, ob.BOX])
    np.testing.assert_array_equal(obstacles.center[0], [20, 25, 0])
    np.testing.assert_array_equal(obstacles.lo[0, 2], -100.0)
    np.testing.assert_array_equal(obstacles.hi[2], [40, 41, 100])
    assert len(ob.obstacles_from_config(None)) == 0 and len(ob.obstacles_from_config({})) == 0
    assert len(ob.obstacles_from_config({"names": []})) == 0
    int_values = ob.obstacles_from_config(_tree(b={"shape": "sphere", "center": [1, 2, 3], "radius": 2}))
    assert int_values.radius.dtype == float and int_values.radius[0] == 2.0


def _with(entry, **changes):
    out = dict(entry)
    for key, value in changes.items():
        if value is ...:
            out.pop(key)
        else:
            out[key] = value
    return out


CONFIG_ERRORS = [
    (["pillar_a"], "world.obstacles"),
    ({"pillar_a": PILLAR}, "world.obstacles.names"),
    ({"names": "pillar_a", "pillar_a": PILLAR}, "world.obstacles.names"),
    ({"names": [3], "pillar_a": PILLAR}, "world.obstacles.names"),
    ({"names": ["pillar_a", "pillar_a"], "pillar_a": PILLAR}, "world.obstacles.names"),
    ({"names": ["pillar.a"], "pillar.a": PILLAR}, "world.obstacles.names"),
    ({"names": ["names"]}, "world.obstacles.names"),
    ({"names": ["pillar_a", "ball"], "pillar_a": PILLAR}, "world.obstacles.ball"),
    ({"names": ["pillar_a"], "pillar_a": PILLAR, "ball": BALL}, "world.obstacles.ball"),
    (_tree(pillar_a=3.0), "world.obstacles.pillar_a"),
    (_tree(pillar_a=[1, 2]), "world.obstacles.pillar_a"),
    (_tree(pillar_a=_with(PILLAR, shape=...)), "world.obstacles.pillar_a.shape"),
    (_tree(pillar_a=_with(PILLAR, shape="cone")), "world.obstacles.pillar_a.shape"),
    (_tree(pillar_a=_with(PILLAR, height=3.0)), "world.obstacles.pillar_a.height"),
    (_tree(ball=_with(BALL, z_min=0.0)), "world.obstacles.ball.z_min"),
    (_tree(wall_left=_with(WALL, radius=1.0)), "world.obstacles.wall_left.radius"),
    (_tree(pillar_a=_with(PILLAR, z_max=...)), "world.obstacles.pillar_a.z_max"),
    (_tree(ball=_with(BALL, radius=...)), "world.obstacles.ball.radius"),
    (_tree(wall_left=_with(WALL, min=...)), "world.obstacles.wall_left.min"),
    (_tree(ball=_with(BALL, center=[1.0, 2.0])), "world.obstacles.ball.center"),
    (_tree(pillar_a=_with(PILLAR, center=[1.0, 2.0, 3.0])), "world.obstacles.pillar_a.center"),
    (_tree(wall_left=_with(WALL, max=[1.0, 2.0])), "world.obstacles.wall_left.max"),
    (_tree(wall_left=_with(WALL, max=5.0)), "world.obstacles.wall_left.max"),
    (_tree(ball=_with(BALL, center=[1.0, float("inf"), 2.0])), "world.obstacles.ball.center"),
    (_tree(ball=_with(BALL, radius=float("nan"))), "world.obstacles.ball.radius"),
    (_tree(pillar_a=_with(PILLAR, z_min=float("-inf"))), "world.obstacles.pillar_a.z_min"),
    (_tree(ball=_with(BALL, radius="big")), "world.obstacles.ball.radius"),
    (_tree(ball=_with(BALL, radius=True)), "world.obstacles.ball.radius"),
    (_tree(ball=_with(BALL, center=[1.0, None, 2.0])), "world.obstacles.ball.center"),
    (_tree(ball=_with(BALL, radius=0.0)), "world.obstacles.ball.radius"),
    (_tree(pillar_a=_with(PILLAR, radius=-1.5)), "world.obstacles.pillar_a.radius"),
    (_tree(pillar_a=_with(PILLAR, z_min=100.0)), "world.obstacles.pillar_a.z_max"),
    (_tree(pillar_a=_with(PILLAR, z_min=5.0, z_max=4.0)), "world.obstacles.pillar_a.z_max"),
    (_tree(wall_left=_with(WALL, max=[40.0, 40.0, 100.0])), "world.obstacles.wall_left.max"),
    (_tree(wall_left=_with(WALL, min=[50.0, 40.0, -50.0])), "world.obstacles.wall_left.max"),
]


@pytest.mark.parametrize(("tree", "field"), CONFIG_ERRORS)
def test_every_config_error_names_its_entry(tree, field):
    with pytest.raises(ConfigError) as error:
        ob.obstacles_from_config(tree)
    assert error.value.field == field, str(error.value)
    assert field in str(error.value)


def test_config_errors_use_the_given_prefix():
    with pytest.raises(ConfigError) as error:
        ob.obstacles_from_config(_tree(ball=_with(BALL, radius=-1.0)), prefix="scenario.world.obstacles")
    assert error.value.field == "scenario.world.obstacles.ball.radius"


def test_config_round_trip():
    obstacles = ob.combine(_mixed(6, count=12), ob.obstacles_from_config(_tree(pillar_a=PILLAR, ball=BALL,
                                                                              wall_left=WALL)))
    tree = ob.obstacles_to_config(obstacles)
    via_yaml = yaml.safe_load(yaml.safe_dump(tree))
    for again in (ob.obstacles_from_config(tree), ob.obstacles_from_config(via_yaml)):
        assert again.names == obstacles.names
        for field in ("kind", "center", "radius", "lo", "hi", "table"):
            np.testing.assert_array_equal(getattr(again, field), getattr(obstacles, field))
    assert ob.obstacles_to_config(ob.obstacles_from_config(tree)) == tree
    assert ob.obstacles_to_config(ob.Obstacles.empty()) == {"names": []}


def test_check_clear_of_names_the_obstacle():
    obstacles = ob.obstacles_from_config(_tree(pillar_a=PILLAR, ball=BALL, wall_left=WALL))
    starts = np.array([[0.0, 0.0, 0.0], [20.0, 27.0, 0.0], [10.0, 10.0, 0.0]])  # #1 is 0.5 m from the pillar
    with pytest.raises(ConfigError) as error:
        ob.check_clear_of(obstacles, starts, 1.3, "start positions")
    assert error.value.field == "world.obstacles.pillar_a"
    assert "within 1.3 m of start positions" in str(error.value) and "start positions[1]" in str(error.value)
    with pytest.raises(ConfigError) as error:
        ob.check_clear_of(obstacles, [30.0, 30.0, 34.0], 1.3, "the target")  # 1 m above the ball
    assert error.value.field == "world.obstacles.ball" and "within 1.3 m of the target" in str(error.value)
    ob.check_clear_of(obstacles, [[30.0, 30.0, 34.31]], 1.3, "the target")  # φ = 1.31 > 1.3
    ob.check_clear_of(ob.Obstacles.empty(), starts, 1.3, "start positions")


# --- generator CLI ---------------------------------------------------------------------------------------

def test_forest_file_loads_and_keeps_the_gap_and_the_clear_zones(tmp_path):
    argv = ["forest", "--count", "30", "--area", "0,-20,50,20", "--radius", "1.0,2.0", "--z", "-100,100",
            "--min-gap", "3", "--keep-clear", "0,0,10,12", "--keep-clear", "50,0,10,8", "--seed", "3"]
    forest = _layout(tmp_path, argv)
    text = (tmp_path / "forest.yaml").read_text()
    assert text.splitlines()[0].startswith("# Made by: python -m fishuav_swarm.obstacle_layout " + " ".join(argv))
    assert len(forest) == 30 and np.all(forest.kind == ob.CYLINDER)
    assert forest.names[0] == "pillar_00" and forest.names[-1] == "pillar_29"
    xy, r = forest.center[:, :2], forest.radius
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) - r[:, None] - r[None]
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() >= 3.0 - 1e-9
    assert np.all((r >= 1.0) & (r <= 2.0))
    assert np.all(forest.lo[:, :2] >= [0, -20]) and np.all(forest.hi[:, :2] <= [50, 20])
    np.testing.assert_array_equal(forest.lo[:, 2], -100.0)
    phi = ob.signed_distance(np.array([[0, 0, 10], [50, 0, 10]]), forest)
    assert np.all(phi[0] > 12.0) and np.all(phi[1] > 8.0)
    assert _layout(tmp_path, argv).names == forest.names  # same seed, same file
    np.testing.assert_array_equal(_layout(tmp_path, argv).center, forest.center)
    assert not np.array_equal(_layout(tmp_path, [*argv[:-1], "4"]).center, forest.center)


def test_wall_file_leaves_the_gap(tmp_path):
    wall = _layout(tmp_path, ["wall", "--axis", "y", "--at", "40", "--span", "-10,30", "--gap-center", "5",
                              "--gap", "8", "--thickness", "1", "--z", "-50,100"])
    assert wall.names == ("wall_lo", "wall_hi") and np.all(wall.kind == ob.BOX)
    np.testing.assert_array_equal(wall.lo, [[-10, 39.5, -50], [9, 39.5, -50]])
    np.testing.assert_array_equal(wall.hi, [[1, 40.5, 100], [30, 40.5, 100]])
    assert not ob.segment_blocked([[5, 0, 0]], [[5, 80, 0]], wall)[0]  # through the gap
    assert ob.segment_blocked([[0, 0, 0]], [[0, 80, 0]], wall)[0]
    header = (tmp_path / "wall.yaml").read_text().splitlines()[0]
    assert header.startswith("# Made by: python -m fishuav_swarm.obstacle_layout wall --axis y --at 40")


BAD_FLAGS = [
    (["forest", "--area", "0,0,10"], "--area"),
    (["forest", "--area", "0,0,a,10"], "--area"),
    (["forest", "--area", "10,0,0,10"], "--area"),
    (["forest", "--area", "0,0,50,50", "--radius", "2,1"], "--radius"),
    (["forest", "--area", "0,0,50,50", "--radius", "0,1"], "--radius"),
    (["forest", "--area", "0,0,50,50", "--z", "5,5"], "--z"),
    (["forest", "--area", "0,0,50,50", "--count", "0"], "--count"),
    (["forest", "--area", "0,0,50,50", "--count", "many"], "--count"),
    (["forest", "--area", "0,0,10,10", "--count", "6"], "--count"),  # at most 4 fit
    (["forest", "--area", "0,0,50,50", "--min-gap", "-1"], "--min-gap"),
    (["forest", "--area", "0,0,50,50", "--keep-clear", "1,2,3"], "--keep-clear"),
    (["forest", "--area", "0,0,50,50", "--keep-clear", "1,2,3,-4"], "--keep-clear"),
    (["forest", "--area", "0,0,50,50", "--seed", "x"], "--seed"),
    (["forest", "--area", "0,0,50,50", "--prefix", "a.b"], "--prefix"),
    (["forest", "--area", "0,0,50,50", "--out", "/nonexistent/dir/f.yaml"], "--out"),
    (["forest"], "--area"),
    (["wall", "--axis", "z", "--at", "1", "--span", "0,10", "--gap-center", "5"], "--axis"),
    (["wall", "--axis", "x", "--at", "inf", "--span", "0,10", "--gap-center", "5"], "--at"),
    (["wall", "--axis", "x", "--at", "1", "--span", "10,0", "--gap-center", "5"], "--span"),
    (["wall", "--axis", "x", "--at", "1", "--span", "0,10", "--gap-center", "5", "--gap", "0"], "--gap"),
    (["wall", "--axis", "x", "--at", "1", "--span", "0,10", "--gap-center", "9"], "--gap-center"),
    (["wall", "--axis", "x", "--at", "1", "--span", "-20,20", "--gap-center", "5", "--thickness", "-1"],
     "--thickness"),
    (["wall", "--axis", "x", "--at", "1", "--span", "-20,20", "--gap-center", "5", "--z", "1"], "--z"),
]


@pytest.mark.parametrize(("argv", "flag"), BAD_FLAGS)
def test_bad_flags_exit_2_naming_the_flag(argv, flag, capsys):
    with pytest.raises(SystemExit) as exit_:
        obstacle_layout.main(argv)
    assert exit_.value.code == 2
    assert flag in capsys.readouterr().err
