"""Several attackers (K >= 1) in the visualisation: markers, the Foxglove view and the plots.

A one-attacker scene given as (1, 3) / (N, 1, 3) draws exactly what (3,) / (N, 3) draw; K attackers get
the ``attacker`` ids 3 j .. 3 j + 2 and ``attacker_estimates`` id j, each in its palette colour. The plot
reads attacker j from the trajectories rows of agent -1 - j (synthetic run directories, no engine run).
"""

from __future__ import annotations

import csv
import importlib
import json

import numpy as np
import pytest
import yaml
from foxglove_protobuf import ENTITY_CUBES, ENTITY_SPHERES, PRIMITIVE_COLOR, color, decode_scene, fields
from marker_lookup import by_key, rgba
from matplotlib.colors import to_hex
from visualization_msgs.msg import Marker, MarkerArray

from fishuav_msgs_py import markers
from fishuav_msgs_py.markers import SceneMarkers, scene, scene_markers, shown_ids
from fishuav_swarm.viz import plot

STAMP = 7.5
IDS = [0, 3, 7, 8, 11]
POSITIONS = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0], [10.0, 2.0, 11.0], [0.0, 6.0, 9.0], [4.0, 4.0, 10.0]])
ZONES = np.array([1, 2, 3, 4, 1])
TARGET = np.array([100.0, 50.0, 10.0])
R_P = 10.0
EDGES = [(0, 1), (1, 2), (0, 3), (3, 4)]
FOOD = POSITIONS + np.array([90.0, 45.0, 0.0])
ATTACKERS = np.array([[20.0, 20.0, 10.0], [-30.0, 5.0, 12.0], [8.0, -25.0, 9.0]])  # (K = 3, 3)
ESTIMATES = ATTACKERS[None, :, :] + 0.1 * np.arange(5)[:, None, None]  # (N, K, 3)
ESTIMATES[1, 2] = np.nan  # UAV row 1 has no estimate of attacker 2 yet
ESTIMATES[4, 0] = np.nan


def build(attacker_position, attacker_estimates, **kwargs) -> MarkerArray:
    return scene_markers(STAMP, IDS, POSITIONS, ZONES, TARGET, attacker_position, R_P, EDGES, FOOD,
                         attacker_estimates, **kwargs)


def f32(color: markers.RGBA) -> tuple[float, ...]:
    return tuple(float(np.float32(c)) for c in color)


# --------------------------------------------------------------------------------------------- markers


def test_palette_starts_with_the_one_attacker_colours_and_cycles():
    assert markers.ATTACKER_COLORS[0] == markers.ATTACKER_COLOR
    assert markers.ATTACKER_ESTIMATE_COLORS[0] == markers.ATTACKER_ESTIMATE_COLOR
    assert len(markers.ATTACKER_ESTIMATE_COLORS) == len(markers.ATTACKER_COLORS) >= 4
    assert len(set(markers.ATTACKER_COLORS)) == len(markers.ATTACKER_COLORS)
    assert markers.attacker_colors(0) == (markers.ATTACKER_COLOR, markers.DANGER_COLOR, markers.WARNING_COLOR,
                                          markers.ATTACKER_ESTIMATE_COLOR)
    one = markers.attacker_colors(1)
    assert one.body == markers.ATTACKER_COLORS[1] and one.danger[:3] == one.warning[:3] == one.body[:3]
    assert 0.0 < one.warning[3] < one.danger[3] < 1.0
    assert markers.attacker_colors(len(markers.ATTACKER_COLORS) + 2) == markers.attacker_colors(2)
    assert markers.attacker_marker_ids(0) == (0, 1, 2) and markers.attacker_marker_ids(2) == (6, 7, 8)
    with pytest.raises(ValueError):
        markers.attacker_colors(-1)


@pytest.mark.parametrize("estimates", [True, False])
def test_one_attacker_as_a_1_by_3_array_draws_exactly_the_same_markers(estimates):
    attacker, est = ATTACKERS[0], ESTIMATES[:, 0] if estimates else None
    flat = build(attacker, est)
    stacked = build(attacker[None, :], None if est is None else est[:, None, :])
    # field by field (message ==), not CDR bytes: serialize_message leaves alignment padding uninitialised, so
    # two equal messages can differ in their bytes (seen here after memory-heavy tests)
    assert flat == stacked
    assert {(m.ns, m.id) for m in flat.markers if m.ns.startswith("attacker")} == (
        {("attacker", 0), ("attacker", 1), ("attacker", 2)} | ({("attacker_estimates", 0)} if estimates else set()))
    # and through the stateful wrapper, with deletions when the attacker goes
    a, b = SceneMarkers(track_target=True), SceneMarkers(track_target=True)
    for step, present in enumerate((True, True, False, True)):
        target = TARGET + [step, 0.0, 0.0]
        one = a.update(STAMP + step, IDS, POSITIONS, ZONES, target, attacker if present else None, R_P, EDGES,
                       FOOD, est)
        many = b.update(STAMP + step, IDS, POSITIONS, ZONES, target, attacker[None, :] if present else None, R_P,
                        EDGES, FOOD, None if est is None else est[:, None, :])
        assert one == many


def test_one_attacker_scene_keeps_its_fields():
    s = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS[0], R_P, EDGES, FOOD, ESTIMATES[:, 0])
    assert s.attacker_positions.shape == (1, 3) and s.attacker_position.tolist() == ATTACKERS[0].tolist()
    assert s.attacker_estimates.shape == (5, 1, 3)
    none = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, None, float("nan"), EDGES)
    assert none.attacker_position is None and none.attacker_positions.shape == (0, 3)
    assert none.attacker_estimates is None and np.isnan(none.attacker_radius)


def test_three_attackers_get_their_ids_and_colours():
    array = build(ATTACKERS, ESTIMATES)
    m = by_key(array)
    attacker_keys = sorted(k for k in m if k[0] == "attacker")
    assert attacker_keys == [("attacker", i) for i in range(9)]
    bodies = [m[("attacker", 3 * j + markers.ATTACKER_BODY_ID)] for j in range(3)]
    dangers = [m[("attacker", 3 * j + markers.ATTACKER_DANGER_ID)] for j in range(3)]
    warnings = [m[("attacker", 3 * j + markers.ATTACKER_WARNING_ID)] for j in range(3)]
    assert [b.type for b in bodies] == [Marker.CUBE] * 3
    assert [d.type for d in dangers + warnings] == [Marker.SPHERE] * 6
    for j in range(3):
        for marker in (bodies[j], dangers[j], warnings[j]):
            p = marker.pose.position
            assert (p.x, p.y, p.z) == pytest.approx(tuple(ATTACKERS[j]))
        assert (dangers[j].scale.x, warnings[j].scale.x) == pytest.approx((2 * R_P, 4 * R_P))
        colors = markers.attacker_colors(j)
        assert rgba(bodies[j]) == f32(colors.body)
        assert rgba(dangers[j]) == f32(colors.danger) and rgba(warnings[j]) == f32(colors.warning)
        assert 0.0 < warnings[j].color.a < dangers[j].color.a < 1.0 == bodies[j].color.a
    assert len({rgba(b) for b in bodies}) == 3
    assert rgba(bodies[0]) == f32(markers.ATTACKER_COLOR) and rgba(dangers[0]) == f32(markers.DANGER_COLOR)
    for j in (1, 2):  # translucent versions of the attacker's own colour
        assert rgba(dangers[j])[:3] == rgba(bodies[j])[:3] == rgba(warnings[j])[:3]

    estimates = [m[("attacker_estimates", j)] for j in range(3)]
    assert ("attacker_estimates", 3) not in m
    assert [e.type for e in estimates] == [Marker.POINTS] * 3
    assert [len(e.points) for e in estimates] == [4, 5, 4]  # the NaN entries are not drawn
    assert rgba(estimates[0]) == f32(markers.ATTACKER_ESTIMATE_COLOR)
    assert len({rgba(e) for e in estimates}) == 3
    assert [rgba(e) for e in estimates] == [f32(markers.attacker_colors(j).estimate) for j in range(3)]
    got = np.array([[p.x, p.y, p.z] for p in estimates[1].points])
    assert got == pytest.approx(ESTIMATES[:, 1])
    # the one-attacker markers are attacker 0's
    single = by_key(build(ATTACKERS[0], ESTIMATES[:, 0]))
    for key in [("attacker", 0), ("attacker", 1), ("attacker", 2), ("attacker_estimates", 0)]:
        assert rgba(single[key]) == rgba(m[key]) and single[key].scale == m[key].scale


def test_an_attacker_that_disappears_is_deleted():
    view = SceneMarkers()
    first = view.update(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS, R_P, EDGES, FOOD, ESTIMATES)
    assert not [m for m in first.markers if m.action == Marker.DELETE]
    assert len([k for k in view.shown if k[0] == "attacker"]) == 9
    second = view.update(STAMP + 0.1, IDS, POSITIONS, ZONES, TARGET, ATTACKERS[:2], R_P, EDGES, FOOD, ESTIMATES[:, :2])
    deleted = [(m.ns, m.id) for m in second.markers if m.action == Marker.DELETE]
    assert deleted == [("attacker", 6), ("attacker", 7), ("attacker", 8), ("attacker_estimates", 2)]
    assert [m.action for m in second.markers[:4]] == [Marker.DELETE] * 4  # deletions first
    assert not set(deleted) & shown_ids(second)
    third = view.update(STAMP + 0.2, IDS, POSITIONS, ZONES, TARGET, None, R_P, EDGES, FOOD, None)
    assert {(m.ns, m.id) for m in third.markers if m.action == Marker.DELETE} == {
        *(("attacker", i) for i in range(6)), ("attacker_estimates", 0), ("attacker_estimates", 1)}
    back = view.update(STAMP + 0.3, IDS, POSITIONS, ZONES, TARGET, ATTACKERS, R_P, EDGES, FOOD, ESTIMATES)
    assert not [m for m in back.markers if m.action == Marker.DELETE]
    assert {(m.ns, m.id) for m in view.clear(STAMP + 0.4).markers} == shown_ids(back)


def test_estimates_may_cover_other_attackers_than_drawn():
    m = by_key(build(None, ESTIMATES))  # as with one attacker: estimates without the attacker itself
    assert not [k for k in m if k[0] == "attacker"]
    assert sorted(k for k in m if k[0] == "attacker_estimates") == [("attacker_estimates", j) for j in range(3)]
    m = by_key(build(ATTACKERS, ESTIMATES[:, :1]))
    assert sorted(k for k in m if k[0] == "attacker_estimates") == [("attacker_estimates", 0)]
    assert len(by_key(build(np.zeros((0, 3)), np.zeros((5, 0, 3))))) == len(by_key(build(None, None)))


@pytest.mark.parametrize("overrides", [
    {"attacker_position": np.zeros((3, 4))},
    {"attacker_position": np.zeros((2, 3, 3))},
    {"attacker_position": np.zeros(4)},
    {"attacker_position": np.where(np.eye(3, 3) > 0, np.nan, 1.0)},
    {"attacker_position": np.array([[1.0, 2.0, np.inf]])},
    {"attacker_position": ATTACKERS, "attacker_radius": -1.0},
    {"attacker_estimates": np.zeros((4, 3, 3))},
    {"attacker_estimates": np.zeros((5, 3, 2))},
    {"attacker_estimates": np.zeros((5, 2))},
    {"attacker_estimates": np.zeros((5, 3, 3, 1))},
    {"attacker_estimates": np.zeros(5)},
])
def test_bad_attacker_shapes_raise(overrides):
    args = dict(attacker_position=ATTACKERS, attacker_estimates=ESTIMATES, attacker_radius=R_P)
    args.update(overrides)
    radius = args.pop("attacker_radius")
    with pytest.raises(ValueError):
        scene_markers(STAMP, IDS, POSITIONS, ZONES, TARGET, args["attacker_position"], radius, EDGES, FOOD,
                      args["attacker_estimates"])
    with pytest.raises(ValueError):
        SceneMarkers().update(STAMP, IDS, POSITIONS, ZONES, TARGET, args["attacker_position"], radius, EDGES, FOOD,
                              args["attacker_estimates"])


# --------------------------------------------------------------------------------------------- Foxglove


def test_foxglove_entities_per_attacker():
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install foxglove-sdk==0.30.3)")
    fox = importlib.import_module("fishuav_swarm.viz.foxglove_view")
    from foxglove.messages import Timestamp

    stamp = Timestamp(7, 500_000_000)
    s = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS, R_P, EDGES, FOOD, ESTIMATES)
    names = ["attacker", "attacker_1", "attacker_2"]
    estimate_names = ["estimates/attacker", "estimates/attacker_1", "estimates/attacker_2"]
    assert [fox.attacker_entity(j) for j in range(3)] == names
    assert [fox.attacker_estimates_entity(j) for j in range(3)] == estimate_names
    assert set(names + estimate_names) <= set(fox.entity_ids(s))
    entities, deleted = decode_scene(fox.scene_update(s, stamp).encode())
    assert not deleted
    for j, name in enumerate(names):
        colors = markers.attacker_colors(j)
        (cube,) = entities[name][ENTITY_CUBES]
        assert color(fields(cube)[PRIMITIVE_COLOR][0]) == pytest.approx(colors.body)
        spheres = [color(fields(raw)[PRIMITIVE_COLOR][0]) for raw in entities[name][ENTITY_SPHERES]]
        assert spheres == [pytest.approx(colors.danger), pytest.approx(colors.warning)]
        dots = entities[estimate_names[j]][ENTITY_SPHERES]
        assert len(dots) == [4, 5, 4][j]
        assert color(fields(dots[0])[PRIMITIVE_COLOR][0]) == pytest.approx(colors.estimate)
    # K = 1 as (1, 3) / (N, 1, 3): the same update as (3,) / (N, 3)
    one = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS[0], R_P, EDGES, FOOD, ESTIMATES[:, 0])
    stacked = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS[:1], R_P, EDGES, FOOD, ESTIMATES[:, :1])
    assert fox.scene_update(one, stamp).encode() == fox.scene_update(stacked, stamp).encode()
    assert "attacker_1" not in fox.entity_ids(one)
    # attacker 2 goes: its entities are deleted by id
    fewer = scene(STAMP, IDS, POSITIONS, ZONES, TARGET, ATTACKERS[:2], R_P, EDGES, FOOD, ESTIMATES[:, :2])
    _, deleted = decode_scene(fox.scene_update(fewer, stamp, fox.entity_ids(s)).encode())
    assert deleted == ["attacker_2", "estimates/attacker_2"]


# --------------------------------------------------------------------------------------------- plot

DT, STEPS, N = 0.5, 24, 5
CAUGHT_AGENT, CAUGHT_STEP, CAUGHT_BY = 4, 15, 1


def _attacker_path(j: int, k: int) -> np.ndarray:
    start = np.array([[60.0, 0.0, 20.0], [0.0, 60.0, 25.0], [-40.0, -40.0, 15.0]])[j]
    return start + k * DT * np.array([[-2.0, 0.5, 0.0], [0.5, -2.0, -0.2], [1.5, 1.5, 0.1]])[j]


def _uav(i: int, k: int) -> np.ndarray:
    return np.array([6.0 * i, 3.0 * (i % 2), 20.0]) + k * DT * np.array([1.0, 1.0, 0.1])


def write_run(run_dir, attackers: int = 3, summary_attackers: bool = True):
    """A minimal run directory with ``attackers`` attackers (agents -1 .. -attackers) and N UAVs."""
    run_dir.mkdir(parents=True)
    extra = [f"wp{j}_{c}" for j in range(1, attackers) for c in "xyz"]
    with open(run_dir / "trajectories.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "agent", "role", "x", "y", "z", "vx", "vy", "vz", "zone", "wf_x", "wf_y", "wf_z",
                    "wp_x", "wp_y", "wp_z", *extra])
        for k in range(STEPS):
            t = repr(k * DT)
            for i in range(N):
                if i == CAUGHT_AGENT and k > CAUGHT_STEP:
                    continue
                p = _uav(i, k)
                estimates = [v + 0.2 for j in range(attackers) for v in _attacker_path(j, k)]
                w.writerow([t, i, "uav", *p, 1.0, 1.0, 0.1, 1 + (i + k) % 4, 50.0, 50.0, 20.0, *estimates])
            for j in range(attackers):
                w.writerow([t, -1 - j, "attacker", *_attacker_path(j, k), 0.0, 0.0, 0.0, "", "", "", "",
                            "", "", "", *[""] * len(extra)])
    columns = ["t", "alive", "captured_total", *[f"captured_by_{j}" for j in range(attackers)] * (attackers > 1),
               "min_separation", "zone_1", "zone_2", "zone_3", "zone_4", "msd_target_diffusion",
               "msd_target_noncooperative", "msd_attacker_diffusion", "msd_attacker_noncooperative",
               *[f"msd_attacker_{j}_{kind}" for j in range(attackers) for kind in ("diffusion", "noncooperative")
                 if attackers > 1], "mean_speed", "centroid_to_target"]
    with open(run_dir / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for k in range(STEPS):
            caught = int(k > CAUGHT_STEP)
            row = {"t": k * DT, "alive": N - caught, "captured_total": caught, "min_separation": 5.0,
                   "zone_1": N - caught, "zone_2": 0, "zone_3": 0, "zone_4": 0, "msd_target_diffusion": 2.0 / (k + 1),
                   "msd_target_noncooperative": 4.0, "msd_attacker_diffusion": 0.5, "msd_attacker_noncooperative": 1.0,
                   "mean_speed": 1.4, "centroid_to_target": 60.0 - k}
            for j in range(attackers if attackers > 1 else 0):
                row[f"captured_by_{j}"] = caught if j == CAUGHT_BY else 0
                row[f"msd_attacker_{j}_diffusion"] = 0.3 * (j + 1)
                row[f"msd_attacker_{j}_noncooperative"] = 0.9 * (j + 1)
            w.writerow(row)
    summary = {"scenario": "evade", "engine": "reference", "n": N, "seed": 3, "captured": [CAUGHT_AGENT],
               "captures": [{"agent": CAUGHT_AGENT, "t": (CAUGHT_STEP + 1) * DT}], "survivors": N - 1,
               "msd": {"target": {"diffusion": 1.0, "noncooperative": 4.0},
                       "attacker": {"diffusion": 0.5, "noncooperative": 1.0}}}
    if summary_attackers:
        summary["attackers"] = [{"name": ["hawk", "kite", "owl"][j], "tactic": ["nearest", "centroid", "ambush"][j],
                                 "speed_ratio": 1.2 + 0.1 * j, "captures": int(j == CAUGHT_BY)}
                                for j in range(attackers)]
    (run_dir / "summary.json").write_text(json.dumps(summary))
    params = {"swarm": {"n": N, "attacker_radius": 6.0}, "mission": {"scenario": "evade", "target": [50.0, 50.0, 20.0]}}
    (run_dir / "config.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return run_dir


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("k3") / "run")


def test_three_attackers_load_with_their_positions(three):
    data = plot.load_run(three)
    assert data.attacker_count == 3 and data.attackers.shape == (3, STEPS, 3)
    for j in range(3):
        expected = np.array([_attacker_path(j, k) for k in range(STEPS)])
        assert data.attackers[j] == pytest.approx(expected)
    assert np.array_equal(data.attacker, data.attackers[0])
    assert data.positions.shape == (STEPS, N, 3) and data.agent_ids.tolist() == list(range(N))
    assert [data.attacker_name(j) for j in range(3)] == ["hawk", "kite", "owl"]
    assert set(data.gone) == {CAUGHT_AGENT}
    panels = plot.timeseries_panels(data)
    assert panels[:2] == ["zones", "survivors"] and "msd_attacker" in panels
    assert plot._indexed_columns(data, "captured_by_") == [0, 1, 2]
    assert list(plot._attacker_msd_columns(data)) == [0, 1, 2]
    colors = [plot.attacker_color(j) for j in range(3)]
    assert colors[0] == plot.ATTACKER_COLOR and len(set(colors)) == 3
    legend = [h.get_label() for h in plot._scene_legend(data)]
    assert {"hawk", "kite", "owl"} <= set(legend)


def test_three_attackers_plot_every_figure(three, tmp_path):
    written = plot.plot_run(three, tmp_path, animation=False)
    assert [p.name for p in written] == ["snapshots.png", "trajectories_3d.png", "timeseries.png", "report.md"]
    for path in written[:3]:
        assert path.stat().st_size > 20_000, path
    report = (tmp_path / "report.md").read_text()
    assert "| attackers | hawk (nearest, speed ratio 1.2, 0 captures); kite (centroid, speed ratio 1.3, 1 capture)" in (
        report)
    assert "□ = attackers (one colour each)" in report and "the attackers' paths" in report
    assert "survivors and captures per attacker" in report
    gif = plot.write_animation(plot.load_run(three), tmp_path / "flight.gif", max_frames=3, dpi=30)
    assert gif.stat().st_size > 1000


def test_the_figures_palette_is_the_markers_one():
    """plot.py keeps a copy (importing the markers costs the figures the ROS message types and numba)."""
    assert plot.ATTACKER_PALETTE == markers.ATTACKER_COLORS
    assert [plot.attacker_color(j) for j in range(8)] == [
        plot.ATTACKER_COLOR if j % len(markers.ATTACKER_COLORS) == 0 else to_hex(markers.attacker_colors(j).body[:3])
        for j in range(8)]


def test_three_attackers_are_drawn_in_their_colours(three):
    data = plot.load_run(three)
    limits = plot._scene_limits(data)
    for j in range(3):  # every attacker with its r_p inside the scene box
        assert np.all(limits[:, 0] <= np.nanmin(data.attackers[j], axis=0) - 6.0)
        assert np.all(limits[:, 1] >= np.nanmax(data.attackers[j], axis=0) + 6.0)
    fig = plot._figure(5, 5)
    ax = fig.add_subplot(projection="3d")
    s = plot.Scene(ax, data, limits)
    s.update(3)
    assert len(s.attacker_lines) == 3 and len(s.spheres) == 3 and s.attacker_line is s.attacker_lines[0]
    assert [line.get_markeredgecolor() for line in s.attacker_lines] == [plot.attacker_color(j) for j in range(3)]
    s.update(4)  # the spheres are replaced, not piled up
    assert len(s.spheres) == 3 and len(ax.collections) == 3


def test_metrics_of_older_runs_are_not_required(tmp_path):
    run_dir = write_run(tmp_path / "old", summary_attackers=False)
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.startswith(("captured_by_", "msd_attacker_", "alive"))]
    (run_dir / "metrics.csv").write_text("\n".join(",".join(line.split(",")[i] for i in keep) for line in lines))
    data = plot.load_run(run_dir)
    assert data.attacker_count == 3 and data.attacker_name(2) == "attacker 2"
    panels = plot.timeseries_panels(data)
    assert "survivors" not in panels and "msd_attacker" not in panels
    plot.plot_run(run_dir, tmp_path / "fig", animation=False)
    assert "| attackers |" not in (tmp_path / "fig" / "report.md").read_text()


def test_one_attacker_loads_as_before(tmp_path):
    run_dir = write_run(tmp_path / "one", attackers=1, summary_attackers=False)
    assert "wp1_x" not in (run_dir / "trajectories.csv").read_text().splitlines()[0]
    data = plot.load_run(run_dir)
    assert data.attacker_count == 1 and data.attacker.shape == (STEPS, 3) and data.attackers.shape == (1, STEPS, 3)
    assert data.attacker == pytest.approx(np.array([_attacker_path(0, k) for k in range(STEPS)]))
    assert data.attacker_name(0) == "attacker 0"
    legend = [h.get_label() for h in plot._scene_legend(data)]
    assert "attacker" in legend and "danger zone r_p = 6 m" in legend and "attacker 0" not in legend
    assert plot._attacker_msd_columns(data) == {} and plot._indexed_columns(data, "captured_by_") == []
    assert plot.timeseries_panels(data)[:2] == ["zones", "survivors"]
    written = plot.plot_run(run_dir, tmp_path / "fig", animation=False)
    report = written[-1].read_text()
    assert "□ = attacker with its danger sphere r_p" in report and "the attacker's path" in report
    assert "| attackers |" not in report
    # a RunData built with the single attacker only (as older code does) still has its attackers
    built = plot.RunData(run_dir=run_dir, times=data.times, agent_ids=data.agent_ids, positions=data.positions,
                         zones=data.zones, attacker=data.attacker, metrics=data.metrics, summary={}, params={},
                         target=None)
    assert built.attacker_count == 1 and np.array_equal(built.attackers[0], data.attacker)
