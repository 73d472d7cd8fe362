"""fishuav_msgs_py.markers: the swarm scene as a visualization_msgs/MarkerArray."""

from __future__ import annotations

import numpy as np
import pytest
from marker_lookup import by_key, rgba
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from fishuav_msgs_py import markers
from fishuav_msgs_py.markers import SceneMarkers, scene_markers, shown_ids

STAMP = 12.25
IDS = [0, 3, 7, 8, 11]  # agent ids, not rows
POSITIONS = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0], [10.0, 2.0, 11.0], [0.0, 6.0, 9.0], [4.0, 4.0, 10.0]])
ZONES = np.array([1, 2, 3, 4, 1])
TARGET = np.array([100.0, 50.0, 10.0])
ATTACKER = np.array([20.0, 20.0, 10.0])
R_P = 10.0
EDGES = [(0, 1), (1, 2), (0, 3), (3, 4)]  # rows
FOOD = POSITIONS + np.array([90.0, 45.0, 0.0])
FOOD[2] = np.nan  # UAV in row 2 has no target estimate yet
ATTACKER_EST = np.tile(ATTACKER, (5, 1)) + 0.1 * np.arange(5)[:, None]


def build(**overrides) -> MarkerArray:
    args = dict(stamp_s=STAMP, uav_ids=IDS, uav_positions=POSITIONS, zones=ZONES, target=TARGET,
                attacker_position=ATTACKER, attacker_radius=R_P, edges=EDGES, food_estimates=FOOD,
                attacker_estimates=ATTACKER_EST)
    args.update(overrides)
    return scene_markers(**args)


def test_full_scene_types_counts_and_ids():
    array = build()
    m = by_key(array)
    assert len(array.markers) == 5 + 3 + 1 + 1 + 2
    assert {k for k in m if k[0] == "uav"} == {("uav", k) for k in IDS}
    expected = {
        ("attacker", markers.ATTACKER_BODY_ID): Marker.CUBE,
        ("attacker", markers.ATTACKER_DANGER_ID): Marker.SPHERE,
        ("attacker", markers.ATTACKER_WARNING_ID): Marker.SPHERE,
        ("target", 0): Marker.LINE_LIST,
        ("edges", 0): Marker.LINE_LIST,
        ("food_estimates", 0): Marker.POINTS,
        ("attacker_estimates", 0): Marker.POINTS,
        **{("uav", k): Marker.SPHERE for k in IDS},
    }
    assert {k: v.type for k, v in m.items()} == expected
    assert all(v.action == Marker.ADD for v in array.markers)
    assert shown_ids(array) == frozenset(expected)


def test_header_lifetime_and_frame_lock():
    for marker in build().markers:
        assert marker.header.frame_id == "world"
        assert (marker.header.stamp.sec, marker.header.stamp.nanosec) == (12, 250_000_000)
        assert (marker.lifetime.sec, marker.lifetime.nanosec) == (0, 0)
        assert marker.frame_locked is False
        assert marker.pose.orientation.w == 1.0
    assert {m.header.frame_id for m in build(frame_id="map").markers} == {"map"}


def test_uav_spheres_positions_sizes_and_zone_colours():
    m = by_key(build())
    assert set(markers.ZONE_COLORS) == {1, 2, 3, 4}
    assert len(set(markers.ZONE_COLORS.values())) == 4
    green, yellow, orange, red = (markers.ZONE_COLORS[z] for z in (1, 2, 3, 4))
    assert green[1] > green[0] and green[1] > green[2]  # I forage
    assert yellow[0] > 0.9 and yellow[1] > 0.7 and yellow[2] < 0.2  # II hold
    assert orange[0] > 0.9 and 0.3 < orange[1] < 0.7 and orange[2] < 0.2  # III recede
    assert red[0] > 0.8 and red[1] < 0.2 and red[2] < 0.2  # IV flee
    for row, k in enumerate(IDS):
        uav = m[("uav", k)]
        assert rgba(uav) == pytest.approx(markers.ZONE_COLORS[int(ZONES[row])])
        assert (uav.scale.x, uav.scale.y, uav.scale.z) == pytest.approx((0.6, 0.6, 0.6))
        p = uav.pose.position
        assert (p.x, p.y, p.z) == pytest.approx(tuple(POSITIONS[row]))


def test_attacker_cube_and_translucent_spheres_of_r_p_and_2_r_p():
    m = by_key(build())
    body = m[("attacker", markers.ATTACKER_BODY_ID)]
    danger = m[("attacker", markers.ATTACKER_DANGER_ID)]
    warning = m[("attacker", markers.ATTACKER_WARNING_ID)]
    for marker in (body, danger, warning):
        p = marker.pose.position
        assert (p.x, p.y, p.z) == pytest.approx(tuple(ATTACKER))
    # RViz sizes a sphere by its diameter: radius r_p -> scale 2 r_p, radius 2 r_p -> scale 4 r_p
    assert (danger.scale.x, danger.scale.y, danger.scale.z) == pytest.approx((2 * R_P,) * 3)
    assert (warning.scale.x, warning.scale.y, warning.scale.z) == pytest.approx((4 * R_P,) * 3)
    assert 0.0 < danger.color.a < 1.0 and 0.0 < warning.color.a < 1.0
    assert body.color.a == 1.0


def test_target_cross_edges_and_estimate_points():
    m = by_key(build())
    target = m[("target", 0)]
    pts = np.array([[p.x, p.y, p.z] for p in target.points])
    assert pts.shape == (4, 3)
    assert pts.mean(axis=0) == pytest.approx(TARGET)
    assert rgba(target) == pytest.approx(markers.TARGET_COLOR)
    assert target.color.g > target.color.r and target.color.g > target.color.b
    assert target.scale.x > 0.0

    edges = m[("edges", 0)]
    assert len(edges.points) == 2 * len(EDGES)
    ends = np.array([[p.x, p.y, p.z] for p in edges.points]).reshape(-1, 2, 3)
    for (i, j), (a, b) in zip(EDGES, ends, strict=True):
        assert a == pytest.approx(POSITIONS[i]) and b == pytest.approx(POSITIONS[j])
    assert edges.scale.x > 0.0

    food, attacker = m[("food_estimates", 0)], m[("attacker_estimates", 0)]
    assert len(food.points) == 4  # the NaN row is not drawn
    assert len(attacker.points) == 5
    assert rgba(food) == pytest.approx(markers.FOOD_ESTIMATE_COLOR)
    assert food.color.b > food.color.r and food.color.b > food.color.g  # blue
    assert rgba(attacker) == pytest.approx(markers.ATTACKER_ESTIMATE_COLOR)
    assert attacker.color.r > 0.9 and attacker.color.b > 0.9 and attacker.color.g < 0.1  # magenta
    for marker in (food, attacker):
        assert marker.scale.x == marker.scale.y == pytest.approx(markers.ESTIMATE_POINT_SIZE)


def test_deletions_when_an_agent_vanishes():
    first = build()
    keep = [0, 1, 3, 4]  # agent 7 (row 2) is gone
    second = build(uav_ids=[IDS[r] for r in keep], uav_positions=POSITIONS[keep], zones=ZONES[keep],
                   edges=[(0, 1), (0, 2), (2, 3)], food_estimates=FOOD[keep], attacker_estimates=ATTACKER_EST[keep],
                   previous_ids=shown_ids(first))
    deleted = [m for m in second.markers if m.action == Marker.DELETE]
    assert [(m.ns, m.id) for m in deleted] == [("uav", 7)]
    assert deleted[0].header.frame_id == "world" and deleted[0].header.stamp.sec == 12
    assert ("uav", 7) not in shown_ids(second)
    assert len(by_key(second)[("edges", 0)].points) == 6


def test_deletions_when_attacker_and_estimates_are_gone():
    first = build()
    second = build(attacker_position=None, food_estimates=None, attacker_estimates=None,
                   previous_ids=shown_ids(first))
    deleted = {(m.ns, m.id) for m in second.markers if m.action == Marker.DELETE}
    assert deleted == {("attacker", 0), ("attacker", 1), ("attacker", 2), ("food_estimates", 0),
                       ("attacker_estimates", 0)}
    # deletions come first, and nothing is both deleted and added
    actions = [m.action for m in second.markers]
    assert actions == sorted(actions, reverse=True)
    assert not deleted & shown_ids(second)


def test_stateful_wrapper_tracks_what_is_shown():
    view = SceneMarkers()
    args = (STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES, FOOD, ATTACKER_EST)
    first = view.update(*args)
    assert not [m for m in first.markers if m.action == Marker.DELETE]
    again = view.update(*args)
    assert not [m for m in again.markers if m.action == Marker.DELETE]
    gone = view.update(STAMP + 0.1, IDS[:3], POSITIONS[:3], ZONES[:3], TARGET, ATTACKER, R_P, [(0, 1)],
                       FOOD[:3], ATTACKER_EST[:3])
    assert {(m.ns, m.id) for m in gone.markers if m.action == Marker.DELETE} == {("uav", 8), ("uav", 11)}
    cleared = view.clear(STAMP + 0.2)
    assert all(m.action == Marker.DELETE for m in cleared.markers)
    assert {(m.ns, m.id) for m in cleared.markers} == shown_ids(gone)
    assert view.shown == frozenset()


def test_serialization_round_trip():
    array = build()
    data = serialize_message(array)
    assert isinstance(data, bytes) and len(data) > 0
    decoded = deserialize_message(data, MarkerArray)
    assert decoded == array
    assert len(decoded.markers) == len(array.markers)
    assert len(by_key(decoded)[("edges", 0)].points) == 2 * len(EDGES)


def test_empty_fleet_and_no_edges():
    array = build(uav_ids=[], uav_positions=np.zeros((0, 3)), zones=np.zeros(0, dtype=int), edges=[],
                  food_estimates=None, attacker_estimates=None, attacker_position=None)
    assert {(m.ns, m.id) for m in array.markers} == {("target", 0), ("edges", 0)}
    assert len(by_key(array)[("edges", 0)].points) == 0
    assert deserialize_message(serialize_message(array), MarkerArray) == array


@pytest.mark.parametrize("overrides", [
    {"zones": np.array([1, 2, 3, 5, 1])},
    {"zones": np.array([1, 2, 3])},
    {"uav_ids": [0, 3, 3, 8, 11]},
    {"uav_ids": [0, 3, -1, 8, 11]},
    {"uav_positions": np.ones((4, 3))},
    {"uav_positions": np.where(np.eye(5, 3) > 0, np.nan, 1.0)},
    {"edges": [(0, 5)]},
    {"edges": [(0, 1, 2)]},
    {"attacker_radius": 0.0},
    {"target": np.array([1.0, np.inf, 0.0])},
    {"food_estimates": np.zeros((4, 3))},
    {"stamp_s": -1.0},
])
def test_invalid_inputs_raise(overrides):
    with pytest.raises(ValueError):
        build(**overrides)


def test_no_attacker_ignores_its_radius():
    array = build(attacker_position=None, attacker_radius=float("nan"))
    assert not [m for m in array.markers if m.ns == "attacker"]


def test_wind_arrow_points_along_the_wind_from_above_the_fleet_and_goes_away_in_still_air():
    wind = np.array([4.0, -1.0, 0.5])
    arrow = by_key(build(wind=wind))[(markers.NS_WIND, 0)]
    assert arrow.type == Marker.ARROW and arrow.action == Marker.ADD
    tail, head = (np.array([p.x, p.y, p.z]) for p in arrow.points)
    assert tail == pytest.approx(POSITIONS.mean(axis=0) + [0.0, 0.0, markers.WIND_ARROW_LIFT])
    assert head - tail == pytest.approx(markers.WIND_ARROW_SCALE * wind)
    assert (markers.NS_WIND, 0) not in by_key(build())
    scene = SceneMarkers()
    scene.update(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES, wind=wind)
    calm = scene.update(STAMP + 0.2, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES)
    assert [(m.ns, m.action) for m in calm.markers if m.ns == markers.NS_WIND] == [(markers.NS_WIND, Marker.DELETE)]
    with pytest.raises(ValueError, match="wind"):
        build(wind=np.array([np.nan, 0.0, 0.0]))


# ----------------------------------------------------------------------------------------------
# obstacles (SPEC §8.2) and the moving target's path (SPEC §8.1)

def _obstacles():
    from fishuav_swarm.core import obstacles as obs

    return obs.combine(obs.cylinder("p1", (25.0, 25.0), 2.0, -100.0, 100.0),
                       obs.sphere("ball", (35.0, 30.0, 30.0), 3.0),
                       obs.box("slab", (30.0, 40.0, -50.0), (45.0, 41.0, 100.0)))


def pose(marker: Marker) -> tuple[float, float, float]:
    return (marker.pose.position.x, marker.pose.position.y, marker.pose.position.z)


def scale(marker: Marker) -> tuple[float, float, float]:
    return (marker.scale.x, marker.scale.y, marker.scale.z)


def test_obstacle_kinds_match_the_core():
    from fishuav_swarm.core import obstacles as obs

    assert (markers.OBSTACLE_SPHERE, markers.OBSTACLE_CYLINDER, markers.OBSTACLE_BOX) == (obs.SPHERE, obs.CYLINDER,
                                                                                           obs.BOX)


def test_obstacles_are_translucent_cylinder_sphere_and_cube_of_their_real_size():
    m = by_key(build(obstacles=_obstacles()))
    cylinder, ball, slab = (m[(markers.NS_OBSTACLES, row)] for row in range(3))
    assert [cylinder.type, ball.type, slab.type] == [Marker.CYLINDER, Marker.SPHERE, Marker.CUBE]
    assert pose(cylinder) == pytest.approx((25.0, 25.0, 0.0)) and scale(cylinder) == pytest.approx((4.0, 4.0, 200.0))
    assert pose(ball) == pytest.approx((35.0, 30.0, 30.0)) and scale(ball) == pytest.approx((6.0, 6.0, 6.0))
    assert pose(slab) == pytest.approx((37.5, 40.5, 25.0)) and scale(slab) == pytest.approx((15.0, 1.0, 150.0))
    for marker in (cylinder, ball, slab):
        assert rgba(marker) == pytest.approx(markers.OBSTACLE_COLOR)
        assert 0.0 < marker.color.a < 1.0 and marker.color.r == marker.color.g == marker.color.b  # grey
        assert marker.pose.orientation.w == 1.0 and marker.action == Marker.ADD
    assert len(build(obstacles=_obstacles()).markers) == len(build().markers) + 3
    assert deserialize_message(serialize_message(build(obstacles=_obstacles())), MarkerArray) == build(
        obstacles=_obstacles())


def test_obstacles_as_plain_arrays_and_none_or_empty_draw_nothing():
    o = _obstacles()
    plain = markers.ObstacleShapes(np.asarray(o.kind), o.center, o.radius, o.lo, o.hi)
    assert build(obstacles=plain) == build(obstacles=o)
    empty = markers.ObstacleShapes(np.zeros(0, int), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    for nothing in (None, empty):
        assert not [mk for mk in build(obstacles=nothing).markers if mk.ns == markers.NS_OBSTACLES]


@pytest.mark.parametrize("bad", [
    dict(kind=np.array([3])),
    dict(radius=np.array([0.0])),
    dict(center=np.array([[np.nan, 0.0, 0.0]])),
    dict(lo=np.zeros((2, 3))),
])
def test_invalid_obstacles_raise(bad):
    fields = dict(kind=np.array([0]), center=np.array([[1.0, 2.0, 3.0]]), radius=np.array([1.0]),
                  lo=np.array([[0.0, 1.0, 2.0]]), hi=np.array([[2.0, 3.0, 4.0]]))
    fields.update(bad)
    with pytest.raises(ValueError):
        build(obstacles=markers.ObstacleShapes(**fields))
    with pytest.raises(ValueError, match="obstacles"):
        build(obstacles=object())


def test_target_path_is_a_thin_green_line_strip_only_when_given():
    path = np.array([[100.0, 40.0, 10.0], [100.0, 45.0, 10.0], [100.0, 50.0, 10.0]])
    line = by_key(build(target_path=path))[(markers.NS_TARGET_PATH, 0)]
    assert line.type == Marker.LINE_STRIP and line.action == Marker.ADD
    assert np.array([[p.x, p.y, p.z] for p in line.points]) == pytest.approx(path)
    assert rgba(line) == pytest.approx(markers.TARGET_PATH_COLOR)
    assert line.color.g > 0.5 > line.color.r and 0.0 < line.scale.x < markers.TARGET_LINE_WIDTH
    assert (markers.NS_TARGET_PATH, 0) not in by_key(build())
    assert (markers.NS_TARGET_PATH, 0) not in by_key(build(target_path=path[:1]))  # one point: no path
    with pytest.raises(ValueError, match="target_path"):
        build(target_path=np.zeros((3, 2)))


def test_scene_markers_tracks_the_moving_target_and_deletes_obstacles_that_go():
    view = SceneMarkers(track_target=True, path_spacing=1.0, path_max_points=5)
    args = (IDS, POSITIONS, ZONES)
    rest = (ATTACKER, R_P, EDGES)
    first = view.update(0.0, *args, TARGET, *rest, obstacles=_obstacles())
    assert (markers.NS_TARGET_PATH, 0) not in shown_ids(first) and view.target_path is None  # not moved yet
    assert {(markers.NS_OBSTACLES, r) for r in range(3)} <= shown_ids(first)
    second = view.update(0.1, *args, TARGET + [0.4, 0.0, 0.0], *rest, obstacles=_obstacles())
    line = by_key(second)[(markers.NS_TARGET_PATH, 0)]
    assert [p.x for p in line.points] == pytest.approx([100.0, 100.4])  # kept start, latest position
    for i in range(2, 12):
        last = view.update(0.1 * i, *args, TARGET + [0.4 * i, 0.0, 0.0], *rest)
    xs = [p.x for p in by_key(last)[(markers.NS_TARGET_PATH, 0)].points]
    assert len(xs) == 5 and xs[-1] == pytest.approx(104.4)  # capped, oldest dropped, ends at the target
    assert np.all(np.diff(xs)[:-1] >= 1.0 - 1e-9)  # kept points are >= spacing apart
    assert view.target_path[:, 0] == pytest.approx(xs)
    assert {(mk.ns, mk.id) for mk in last.markers if mk.action == Marker.DELETE} == set()  # deleted at i = 2
    gone = view.update(2.0, *args, TARGET + [20.0, 0.0, 0.0], *rest, obstacles=None, target_path=np.zeros((2, 3)))
    given = by_key(gone)[(markers.NS_TARGET_PATH, 0)]
    assert [p.x for p in given.points] == [0.0, 0.0]  # a given path replaces the tracked one


def test_obstacles_not_given_any_more_are_deleted():
    view = SceneMarkers()
    view.update(0.0, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES, obstacles=_obstacles())
    later = view.update(0.1, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES)
    assert {(mk.ns, mk.id) for mk in later.markers if mk.action == Marker.DELETE} == {
        (markers.NS_OBSTACLES, r) for r in range(3)}


def test_a_static_target_never_draws_a_path():
    view = SceneMarkers(track_target=True)
    for i in range(5):
        array = view.update(0.1 * i, IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES)
    assert not [mk for mk in array.markers if mk.ns == markers.NS_TARGET_PATH] and view.target_path is None


@pytest.mark.parametrize("ids", [IDS, [0, -1, 2, 3, 4], [0, 1, 2, 2**31, 4], [0, 1, 1, 3, 4]],
                         ids=["valid", "negative", "too_large", "duplicate"])
@pytest.mark.parametrize("dtype", [np.int64, np.int32, np.uint64])
def test_scene_takes_an_integer_id_array_as_it_takes_the_ints(ids, dtype):
    """The array fast path (EngineBag passes the fleet's ids as an array): the same Scene, the same errors."""
    if dtype is not np.int64 and any(k < 0 or k > np.iinfo(dtype).max for k in ids):
        pytest.skip("not representable in this dtype")
    array = np.array(ids, dtype=dtype)
    args = (STAMP, None, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES, FOOD, ATTACKER_EST)

    def outcome(uav_ids):
        try:
            return markers.scene(args[0], uav_ids, *args[2:])
        except ValueError as exc:
            return str(exc)

    from_array, from_items = outcome(array), outcome(tuple(array))  # the loop sees the array's own scalars
    if isinstance(from_items, str):
        assert from_array == from_items
        return
    assert from_array.uav_ids == from_items.uav_ids == tuple(int(k) for k in ids)
    assert all(type(k) is int for k in from_array.uav_ids)
    assert markers.scene(args[0], list(ids), *args[2:]).uav_ids == from_array.uav_ids
