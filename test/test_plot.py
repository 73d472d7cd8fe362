"""``python -m fishuav_swarm.plot``: figures, report and GIF of small evade / forage / capture runs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from matplotlib import image as mpimg

from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import run_reference
from fishuav_swarm.outputs import TRAJECTORY_COLUMNS
from fishuav_swarm.viz import plot

PNGS = ("snapshots.png", "trajectories_3d.png", "timeseries.png")


def make_run(root, scenario, n=6, duration=12.0, **attacker):
    overrides = {"swarm": {"n": n}}
    if attacker:
        overrides["attacker"] = attacker
    out = root / f"{scenario}-{n}"
    summary = run_reference(load_config(scenario, overrides=overrides), vehicle="kinematic", duration=duration,
                            out_dir=out, show_progress=False)
    return out, summary


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {"evade": make_run(root, "evade"), "forage": make_run(root, "forage", n=5),
            "capture": make_run(root / "capture", "evade", speed_ratio=1.6, capture_radius=2.5)}


def assert_real_image(path):
    assert path.stat().st_size > 20_000, path
    pixels = mpimg.imread(path)[..., :3]
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300, path
    assert pixels.std() > 0.02, f"{path} is (nearly) one colour"
    rgb = (pixels[::3, ::3].reshape(-1, 3) * 255).astype(np.uint32)
    assert len(np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2])) > 50, path  # markers, lines, text


def assert_report(out, scenario, images=PNGS):
    report = (out / "report.md").read_text()
    assert f"# fishuav run report: {scenario}" in report
    assert f"| scenario | {scenario} |" in report
    for name in images:
        assert f"]({name})" in report, name
    assert "| MSD target, diffusion / non-coop |" in report
    return report


@pytest.mark.parametrize("name", ["evade", "forage"])
def test_plot_run_writes_figures_and_report(runs, tmp_path, monkeypatch, name):
    run_dir, summary = runs[name]
    messages = []
    if name == "forage":  # animation requested but Pillow "missing": skipped with a message
        monkeypatch.setattr(plot, "pillow_available", lambda: False)
    written = plot.plot_run(run_dir, tmp_path / "fig", animation=name == "forage", log=messages.append)
    assert [p.name for p in written] == [*PNGS, "report.md"]
    assert (messages and "Pillow" in messages[0]) if name == "forage" else not messages
    for png in PNGS:
        assert_real_image(tmp_path / "fig" / png)
    assert not (tmp_path / "fig" / "flight.gif").exists()
    report = assert_report(tmp_path / "fig", summary["scenario"])
    assert f"| UAVs N | {summary['n']} |" in report
    data = plot.load_run(run_dir)
    assert data.positions.shape == (len(data.times), summary["n"], 3)
    if name == "forage":
        assert data.attacker is None and "no attacker" in report
        assert not np.isfinite(data.metrics["msd_attacker_diffusion"]).any()
    else:
        assert data.attacker is not None and np.isfinite(data.attacker).all()
        assert data.target.tolist() == [50.0, 50.0, 50.0]


def test_captured_uavs_disappear_and_are_marked(runs, tmp_path):
    run_dir, summary = runs["capture"]
    assert summary["captures"], "the fast attacker should catch someone"
    data = plot.load_run(run_dir)
    gone = data.gone
    assert {int(data.agent_ids[j]) for j in gone} == set(summary["captured"])
    assert all(kind == "captured" for _, _, kind in gone.values())
    assert np.isfinite(data.positions[-1, :, 0]).sum() == summary["n"] - len(summary["captured"])
    plot.plot_run(run_dir, tmp_path, animation=False)
    for png in PNGS:
        assert_real_image(tmp_path / png)
    report = assert_report(tmp_path, "evade")
    assert f"| captured | {len(summary['captured'])} (" in report


def test_snapshot_instants_span_the_run():
    assert plot.snapshot_steps(300).tolist() == [0, 60, 120, 179, 239, 299]
    assert plot.snapshot_steps(3).tolist() == [0, 1, 2]


def test_animation_is_a_short_gif(tmp_path):
    run_dir, _ = make_run(tmp_path, "evade", n=3, duration=1.0)
    written = plot.plot_run(run_dir)  # default output folder, animation on
    gif = run_dir / "figures" / "flight.gif"
    assert gif in written and "](flight.gif)" in (run_dir / "figures" / "report.md").read_text()
    from PIL import Image

    with Image.open(gif) as im:
        assert im.format == "GIF" and 2 <= im.n_frames <= 5  # 5 steps; identical frames may merge
        assert im.size[0] > 300


def test_animation_is_subsampled(runs, tmp_path):
    data = plot.load_run(runs["evade"][0])  # 60 steps
    gif = plot.write_animation(data, tmp_path / "a.gif", max_frames=4, dpi=30)
    from PIL import Image

    with Image.open(gif) as im:
        assert 2 <= im.n_frames <= 4


def cli(*args):
    return subprocess.run([sys.executable, "-m", "fishuav_swarm.plot", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def test_cli_writes_to_out_and_exits_0(runs, tmp_path):
    result = cli(runs["forage"][0], "--out", tmp_path / "cli", "--no-animation")
    assert result.returncode == 0, result.stderr
    assert str(tmp_path / "cli" / "report.md") in result.stdout
    for png in PNGS:
        assert (tmp_path / "cli" / png).is_file()


def test_cli_exits_2_for_a_directory_that_is_not_a_run(tmp_path):
    result = cli(tmp_path, "--no-animation")
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {tmp_path} is not a run directory: no trajectories.csv")
    assert "Traceback" not in result.stderr and not result.stdout
    assert not (tmp_path / "figures").exists()


@pytest.mark.parametrize("case", ["missing", "not_csv", "header_only"])
def test_main_exits_2_for_other_non_runs(tmp_path, capsys, case):
    target = tmp_path / "nothing"
    if case != "missing":
        target.mkdir()
        (target / "metrics.csv").write_text("t\n0.0\n")
        (target / "trajectories.csv").write_text("hello,world\n1,2\n" if case == "not_csv"
                                                 else ",".join(TRAJECTORY_COLUMNS) + "\n")
    assert plot.main([str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(target) in err
    assert {"missing": "is not a directory", "not_csv": "no column", "header_only": "no rows"}[case] in err
    assert not (target / "figures").exists()



def test_half_written_run_still_plots(runs, tmp_path):
    """A run killed mid-write: the last line is cut, the last step lacks rows (attacker NaN there)."""
    source = runs["evade"][0]
    for name in ("metrics.csv", "summary.json", "config.yaml"):
        (tmp_path / name).write_bytes((source / name).read_bytes())
    text = (source / "trajectories.csv").read_text()
    (tmp_path / "trajectories.csv").write_text(text[: int(len(text) * 0.6)])  # cuts a row in the middle
    data = plot.load_run(tmp_path)
    assert len(data.times) < 60 and np.isnan(data.attacker[-1]).all()
    assert_real_image(plot.plot_snapshots(data, tmp_path / "snapshots.png"))


def test_a_windy_run_shows_its_wind_in_the_timeseries_and_the_report(tmp_path):
    overrides = {"swarm": {"n": 4}, "vehicle": {"linear_drag": 0.1},
                 "world": {"wind": {"mean": [3.0, 1.0, 0.0], "gust_std": 0.5}}}
    out = tmp_path / "windy"
    summary = run_reference(load_config("forage", overrides=overrides), vehicle="dynamic", duration=6.0,
                            out_dir=out, show_progress=False, record=False)
    assert summary["wind"]["mean_m_s"][0] == pytest.approx(3.0, abs=1.0)
    data = plot.load_run(out)
    assert np.isfinite(data.metrics["wind_x"]).all() and np.isfinite(data.metrics["velocity_tracking_rms"][1:]).all()
    written = plot.plot_run(out, animation=False)
    calm = plot.plot_run(make_run(tmp_path, "forage", n=4, duration=6.0)[0], animation=False)
    windy_png, calm_png = (next(p for p in w if p.name == "timeseries.png") for w in (written, calm))
    assert mpimg.imread(windy_png).shape[0] > mpimg.imread(calm_png).shape[0]  # one panel more
    report = (out / "figures" / "report.md").read_text()
    assert "| mean wind (ENU) | (" in report and "gusts σ 0.5 m/s" in report and "| velocity tracking RMS |" in report


# ---------------------------------------------------------------------------------------------------------
# obstacles (SPEC §8.2) and a moving target (SPEC §8.1)

OBSTACLES = {"names": ["p1", "ball", "slab"],
             "p1": {"shape": "cylinder", "center": [3.0, 3.0], "radius": 1.0, "z_min": -100.0, "z_max": 100.0},
             "ball": {"shape": "sphere", "center": [16.0, 16.0, 14.0], "radius": 2.0},
             "slab": {"shape": "box", "min": [20.0, 8.0, -50.0], "max": [30.0, 9.0, 100.0]}}
CIRCLE = {"kind": "circle", "speed": 1.0, "radius": 20.0}


@pytest.fixture(scope="module")
def obstacle_run(tmp_path_factory):
    overrides = {"swarm": {"n": 5}, "world": {"obstacles": OBSTACLES}, "mission": {"target_motion": CIRCLE}}
    out = tmp_path_factory.mktemp("obstacles") / "run"
    summary = run_reference(load_config("forage", overrides=overrides), vehicle="kinematic", duration=12.0,
                            out_dir=out, show_progress=False, record=False)
    return out, summary


def test_a_run_with_obstacles_and_a_moving_target_loads_both(obstacle_run):
    run_dir, summary = obstacle_run
    assert summary["obstacle_collisions"] is not None and summary["target_motion"]["kind"] == "circle"
    data = plot.load_run(run_dir)
    assert data.obstacles.names == ("p1", "ball", "slab") and data.obstacles.kind.tolist() == [1, 0, 2]
    assert data.target_track.shape == (len(data.times), 3) and np.isfinite(data.target_track).all()
    assert data.target_track[0] == pytest.approx([70.0, 50.0, 50.0])  # circle start: centre + (radius, 0, 0)
    assert np.linalg.norm(data.target_track[-1] - data.target_track[0]) > 5.0  # it moved
    assert data.target_path.shape == data.target_track.shape
    assert data.body_radius == pytest.approx(0.3)
    panels = plot.timeseries_panels(data)
    assert panels[-2:] == ["clearance", "tracking"]


def test_obstacles_and_moving_target_show_in_every_figure_and_the_report(obstacle_run, runs, tmp_path):
    run_dir, summary = obstacle_run
    written = plot.plot_run(run_dir, tmp_path / "fig", animation=False)
    assert [p.name for p in written] == [*PNGS, "report.md"]
    for png in PNGS:
        assert_real_image(tmp_path / "fig" / png)
    report = assert_report(tmp_path / "fig", "forage")
    assert "| obstacle collisions | 0 with obstacles (1 sphere, 1 cylinder, 1 box)" in report
    assert f"| min clearance | {summary['min_clearance_m']:.2f} m (φ_o − r_b, r_b = 0.3 m) |" in report
    assert "| target motion | circle, estimator position |" in report
    assert f"| tracking lag | {summary['target_motion']['tracking_lag_m']:.2f} m (mean" in report
    assert "grey = obstacles" in report and "green line = the target's path" in report
    # two panels more than the same forage run without them (same N, static target, no obstacles)
    calm = plot.plot_run(runs["forage"][0], tmp_path / "calm", animation=False)
    heights = [mpimg.imread(next(p for p in w if p.name == "timeseries.png")).shape[0] for w in (written, calm)]
    assert heights[0] > heights[1] * 1.25


def test_a_run_without_obstacles_or_moving_target_has_no_new_panels_or_rows(runs, tmp_path):
    for name in ("forage", "evade"):
        data = plot.load_run(runs[name][0])
        assert data.obstacles is None and data.target_track is None and data.target_path is None
        assert "clearance" not in plot.timeseries_panels(data) and "tracking" not in plot.timeseries_panels(data)
        plot.plot_run(runs[name][0], tmp_path / name, animation=False)
        report = (tmp_path / name / "report.md").read_text()
        for row in ("obstacle collisions", "min clearance", "target motion", "tracking lag"):
            assert f"| {row} |" not in report, (name, row)
        assert "grey = obstacles" not in report and "target's path" not in report


def test_collisions_are_marked_and_reported(obstacle_run, tmp_path):
    """A copy of the run with two UAV-steps inside an obstacle (the collision fields edited in)."""
    source, _ = obstacle_run
    for name in ("trajectories.csv", "config.yaml"):
        (tmp_path / name).write_bytes((source / name).read_bytes())
    with open(source / "metrics.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows, fields = list(reader), reader.fieldnames
    rows[20]["obstacle_collisions"], rows[20]["min_clearance"] = "2", "-0.1"
    with open(tmp_path / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    summary = json.loads((source / "summary.json").read_text())
    summary["obstacle_collisions"] = {"count": 2, "agents": [1, 3], "first_time_s": 4.0}
    summary["min_clearance_m"] = -0.1
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    plot.plot_run(tmp_path, animation=False)
    report = (tmp_path / "figures" / "report.md").read_text()
    assert "| obstacle collisions | 2 UAV-steps (agents 1, 3, first at 4.0 s) with obstacles" in report
    assert "| min clearance | -0.10 m" in report
    assert_real_image(tmp_path / "figures" / "timeseries.png")


def test_older_or_unreadable_configs_still_plot(obstacle_run, tmp_path):
    source, _ = obstacle_run
    document = yaml.safe_load((source / "config.yaml").read_text())
    params = next(iter(document.values()))["ros__parameters"]
    cases = {}
    # a key this version does not know: load_config refuses it, the obstacles tree alone still loads
    cases["unknown_key"] = {**params, "swarm": {**params["swarm"], "no_such_key": 1}}
    # obstacles that do not parse: plotted without them
    cases["bad_obstacles"] = {**params, "world": {**params["world"], "obstacles": {"names": ["a"], "a": {}}}}
    # a run from before the new keys: no world.obstacles, no target columns in metrics.csv
    cases["old"] = {k: v for k, v in params.items() if k != "world"}
    new_columns = ("target_x", "target_y", "target_z", "tracking_lag", "min_clearance", "obstacle_collisions")
    for case, tree in cases.items():
        run_dir = tmp_path / case
        run_dir.mkdir()
        for name in ("trajectories.csv", "metrics.csv", "summary.json"):
            (run_dir / name).write_bytes((source / name).read_bytes())
        (run_dir / "config.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": tree}}))
        if case == "old":
            lines = (source / "metrics.csv").read_text().splitlines()
            header = lines[0].split(",")
            keep = [i for i, name in enumerate(header) if name not in new_columns]
            (run_dir / "metrics.csv").write_text("\n".join(",".join(line.split(",")[i] for i in keep)
                                                           for line in lines) + "\n")
            (run_dir / "summary.json").write_text("{}")
        data = plot.load_run(run_dir)
        assert (data.obstacles is not None) == (case == "unknown_key"), case
        assert (data.target_track is None) == (case == "old"), case
        written = plot.plot_run(run_dir, animation=False)
        for png in PNGS:
            assert_real_image(run_dir / "figures" / png)
        report = (run_dir / "figures" / "report.md").read_text()
        assert ("| target motion |" in report) == (case != "old"), case
        assert len(written) == 4


def test_obstacle_polygons_are_cut_to_the_scene():
    from fishuav_swarm.core import obstacles as obs

    limits = np.array([[0.0, 50.0], [0.0, 50.0], [0.0, 60.0]])
    o = obs.combine(obs.cylinder("p", (10.0, 10.0), 1.0, -100.0, 100.0),  # infinite: cut to z 0..60, no caps
                    obs.cylinder("short", (20.0, 20.0), 1.0, 5.0, 10.0),  # inside: two caps
                    obs.box("wall", (40.0, -10.0, -5.0), (45.0, 80.0, 10.0)),  # cut to y 0..50, z 0..10
                    obs.sphere("far", (100.0, 100.0, 30.0), 2.0),  # outside: left out
                    obs.sphere("edge", (49.5, 25.0, 30.0), 2.0))  # half out: vertices moved onto x = 50
    polygons = plot.obstacle_polygons(o, limits)
    segments = plot.CYLINDER_SEGMENTS
    quads = plot.SPHERE_SEGMENTS * plot.SPHERE_SEGMENTS // 2
    assert len(polygons) == segments + (segments + 2) + 6 + quads
    points = np.concatenate(polygons)
    assert np.all(points >= limits[:, 0] - 1e-9) and np.all(points <= limits[:, 1] + 1e-9)
    pillar = np.concatenate(polygons[:segments])
    assert pillar[:, 2].min() == 0.0 and pillar[:, 2].max() == 60.0
    wall = np.concatenate(polygons[2 * segments + 2:2 * segments + 8])
    assert wall.min(axis=0).tolist() == [40.0, 0.0, 0.0] and wall.max(axis=0).tolist() == [45.0, 50.0, 10.0]
    assert plot.obstacle_polygons(None, limits) == []


def test_the_animation_draws_obstacles_and_the_moving_target(obstacle_run, tmp_path):
    data = plot.load_run(obstacle_run[0])
    gif = plot.write_animation(data, tmp_path / "a.gif", max_frames=3, dpi=40)
    from PIL import Image

    with Image.open(gif) as im:
        assert 2 <= im.n_frames <= 3


# ---------------------------------------------------------------------------------------------------------
# speed (issue 16): the PNG writer, the second process, the snapshots drawn by one moving axes


def pixels(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def test_png_bytes_decode_to_the_canvas(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    rgb[:10] = 255  # flat rows too
    (tmp_path / "a.png").write_bytes(plot.png_bytes(rgb, dpi=90))
    with Image.open(tmp_path / "a.png") as im:
        assert im.format == "PNG" and im.mode == "RGB" and im.size == (53, 37)
        assert im.info["dpi"] == pytest.approx((90, 90), abs=0.01)
        assert im.info["Software"].startswith("Matplotlib version")
        assert np.array_equal(np.asarray(im), rgb)


def test_two_processes_draw_the_same_figures_as_one(runs, tmp_path):
    data = plot.load_run(runs["capture"][0])
    for processes in (1, 2):
        (tmp_path / str(processes)).mkdir()
        written = plot.write_figures(data, tmp_path / str(processes), processes=processes)
        assert [p.name for p in written] == list(PNGS)
    for png in PNGS:
        assert np.array_equal(pixels(tmp_path / "1" / png), pixels(tmp_path / "2" / png)), png


def test_a_failing_second_process_leaves_the_figure_to_this_one(runs, tmp_path, monkeypatch):
    import os

    parent, draw = os.getpid(), plot.plot_timeseries

    def fails_in_the_child(data, path):
        if os.getpid() != parent:
            raise RuntimeError("no luck")
        return draw(data, path)

    monkeypatch.setattr(plot, "plot_timeseries", fails_in_the_child)
    messages = []
    written = plot.write_figures(plot.load_run(runs["evade"][0]), tmp_path, processes=2, log=messages.append)
    assert [p.name for p in written] == list(PNGS)
    assert_real_image(tmp_path / "timeseries.png")
    assert len(messages) == 1 and "RuntimeError: no luck" in messages[0] and "drawn here" in messages[0]


def test_figures_with_another_thread_running(runs, tmp_path):
    """As after a ROS run: the fork happens while another thread holds a lock and works."""
    import threading

    lock, stop = threading.Lock(), threading.Event()

    def busy():
        while not stop.is_set():
            with lock:
                sum(range(1000))

    worker = threading.Thread(target=busy, daemon=True)
    worker.start()
    try:
        written = plot.plot_run(runs["evade"][0], tmp_path, animation=False)
    finally:
        stop.set()
        worker.join()
    for png in PNGS:
        assert_real_image(tmp_path / png)
    assert written[-1].name == "report.md"


def test_one_process_when_asked(monkeypatch):
    monkeypatch.setenv(plot.PROCESSES_VARIABLE, "1")
    assert plot.figure_processes() == 1
    monkeypatch.delenv(plot.PROCESSES_VARIABLE)
    import os

    assert plot.figure_processes() == (2 if len(os.sched_getaffinity(0)) >= 2 else 1)


def test_each_snapshot_panel_shows_its_own_instant(runs, tmp_path):
    """One axes draws the six panels: each panel differs from the others (the fleet moved), and a panel is
    what a figure of that instant alone shows in the same place (its decorations and scene)."""
    data = plot.load_run(runs["capture"][0])
    image = pixels(plot.plot_snapshots(data, tmp_path / "snapshots.png")).astype(int)
    height, width = image.shape[:2]
    rows, cols = 2, 3
    top, bottom = round(height * (1 - 0.93)), round(height * (1 - 0.08))
    panel_h, panel_w = (bottom - top) // rows, round(width * 0.98) // cols
    panels = [image[top + r * panel_h + 40: top + (r + 1) * panel_h - 10, c * panel_w + 20: (c + 1) * panel_w - 20]
              for r in range(rows) for c in range(cols)]
    for i in range(len(panels)):
        assert panels[i].std() > 5  # drawn
        for j in range(i):
            assert np.abs(panels[i] - panels[j]).max() > 50, (i, j)  # a different scene
    # the stamped decorations sit where an axes drawing its own would: compare the last panel with a figure of
    # that instant alone, its axes at the same place
    k = int(plot.snapshot_steps(len(data.times))[-1])
    fig = plot._figure(15.0, 10.0, dpi=plot.SNAPSHOT_DPI)
    fig.subplots_adjust(left=0.0, right=0.98, top=0.93, bottom=0.08, wspace=0.0, hspace=0.1)
    box = fig.add_gridspec(2, 3)[5].get_position(fig)
    (position,), _ = plot._pixel_boxes(fig, [box], plot.SNAPSHOT_DPI)
    ax = fig.add_axes(position, projection="3d")
    limits = plot._scene_limits(data)
    scene = plot.Scene(ax, data, limits, zoom=1.08)
    scene.update(k)
    fig.canvas.draw()
    alone = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    region = (slice(top + panel_h + 40, bottom - 10), slice(2 * panel_w + 20, 3 * panel_w - 20))
    difference = np.abs(image[region] - alone[region]).max(axis=2)
    assert difference.max() <= 2  # compositing the stamp rounds its translucent pixels; shifted, it would differ


@pytest.mark.parametrize("span", [(0.2, 30.0), (0.05, 2000.0)])  # 1-2-5 ticks; decades, 10^k labels
def test_minor_log_ticks_as_one_line_are_the_same_pixels(span):
    values = np.geomspace(*span, 50)
    images = []
    for one_line in (False, True):
        fig = plot._figure(4, 3)
        ax = fig.add_subplot()
        ax.plot(values)
        plot._log_axis(ax, [values])
        if one_line:
            plot._minor_ticks_as_one_line(ax)
            assert isinstance(ax.yaxis.get_minor_locator(), plot.NullLocator)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba()).copy())
    assert np.array_equal(*images)
