"""``python -m fishuav_swarm.plot``: figures, report and GIF of small evade / forage / capture runs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib import image as mpimg

from fishuav_swarm import plot
from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import run_reference
from fishuav_swarm.outputs import TRAJECTORY_COLUMNS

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
