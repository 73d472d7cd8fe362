"""Fast where people feel it (issue 16): the GIF renders in the background, the command returns; bench/cli.py."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import tagged_env, worker_pids
from PIL import Image

from fishuav_swarm import run
from fishuav_swarm.viz import plot

REPO = Path(__file__).resolve().parents[1]
PLOT_PROCESS = r"fishuav_swarm\.plot"


def _alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except OSError:
        return False


def _complete_gif(path: Path) -> int:
    """The frame count of a GIF that opens and decodes to its last frame (raises if it is cut short)."""
    with Image.open(path) as im:
        assert im.format == "GIF"
        frames = im.n_frames
        im.seek(frames - 1)
        im.load()
    return frames


def test_the_gif_renders_in_the_background_and_appears_complete(tmp_path):
    out = tmp_path / "run"
    env = tagged_env("gif")
    cmd = [sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--scenario", "evade", "--n", "6",
           "--vehicle", "kinematic", "--duration", "8", "--no-record", "--quiet", "--out", str(out)]
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=180)
    returned = time.time()  # capture_output: the detached render holds none of the command's pipes
    assert done.returncode == 0, done.stderr[-2000:]
    found = re.search(r"flight\.gif is being rendered in the background \(pid (\d+)\): (\S+)", done.stdout)
    assert found, done.stdout
    pid, gif = int(found.group(1)), Path(found.group(2))
    assert gif == out / "figures" / "flight.gif"
    assert re.search(r"figures and report +\S+report\.md \([\d.]+ s\)", done.stdout), done.stdout
    figures = out / "figures"
    for name in ("snapshots.png", "trajectories_3d.png", "timeseries.png", "report.md"):
        assert (figures / name).is_file(), name  # written before the command returned
    assert (out / "summary.json").stat().st_mtime <= (figures / "report.md").stat().st_mtime
    report = (figures / "report.md").read_text()
    assert "](flight.gif)" in report and "Rendered in the background" in report
    deadline = time.monotonic() + 150
    while _alive(pid):  # whenever the GIF is there, it is whole (written under another name, then renamed)
        assert time.monotonic() < deadline, "background render still running"
        if gif.exists():
            assert _complete_gif(gif) >= 2
        time.sleep(0.05)
    assert _complete_gif(gif) >= 2
    assert gif.stat().st_mtime > returned - 0.5  # it appeared after the command returned (not blocking it)
    assert not list(figures.glob(".flight.gif*")) and not (figures / "flight.gif.error").exists()
    assert not worker_pids("gif", PLOT_PROCESS)  # nothing left behind


def test_wait_and_off_keep_the_gif_in_the_command(tmp_path, capsys):
    common = ["--engine", "reference", "--scenario", "evade", "--n", "3", "--vehicle", "kinematic", "--duration", "1",
              "--no-record", "--quiet"]
    assert run.main([*common, "--out", str(tmp_path / "wait"), "--animation", "wait"]) == 0
    assert "in the background" not in capsys.readouterr().out
    assert _complete_gif(tmp_path / "wait" / "figures" / "flight.gif") >= 2
    assert run.main([*common, "--out", str(tmp_path / "off"), "--animation", "off"]) == 0
    assert not (tmp_path / "off" / "figures" / "flight.gif").exists()
    assert "flight.gif" not in (tmp_path / "off" / "figures" / "report.md").read_text()


def test_a_failed_background_render_says_why(tmp_path):
    with pytest.raises(plot.NotARunError):
        plot.render_animation(tmp_path, tmp_path / "figures")
    assert "was not written" in (tmp_path / "figures" / "flight.gif.error").read_text()
    assert not (tmp_path / "figures" / "flight.gif").exists()
    with pytest.raises(ValueError, match="animation"):
        plot.animation_mode("later")


def _bench_cli():
    sys.path.insert(0, str(REPO / "bench"))
    import cli

    return cli


def test_bench_cli_table_and_breakdown():
    cli = _bench_cli()
    marks = {"config": 1.0, "summary": 5.0, "bag": 5.5, "timeseries": 7.0, "gif": 9.0, "report": 9.1}
    waited = cli.breakdown(marks, end=9.2, loop=3.5, background=False)
    assert waited == pytest.approx({"start": 1.0, "loop": 3.5, "rest of run": 1.0, "GIF": 2.0, "figures": 1.6,
                                    "exit": 0.1})
    timed = cli.breakdown(marks, end=9.2, loop=3.5, background=False, figures=3.0)  # the figures began at 6.1
    assert timed == pytest.approx({"start": 1.0, "loop": 3.5, "rest of run": 1.6, "GIF": 2.0, "figures": 1.0,
                                   "exit": 0.1})
    background = cli.breakdown({**marks, "gif": 12.0}, end=9.2, loop=3.5, background=True)
    assert background["figures"] == pytest.approx(3.6) and background["GIF after return"] == pytest.approx(2.8)
    row = {"command": "python -m fishuav_swarm.run --n 3", "sim_s": 10.0, "wall_s": 5.0, "cpu_s": 4.0,
           "loop_rtf": 4.0, "engine": {"kind": "ReferenceEngine.step loop", "rtf": 20.0}, "breakdown": waited}
    table = cli.markdown_table([row, {**row, "engine": {"kind": "graph_floor packed ceiling", "rtf": 8.0}}])
    lines = table.splitlines()
    assert lines[0].startswith("| command | simulated s | whole wall s |") and len(lines) == 4
    assert "| 10.0 | 5.0 | 4.0 | 2.0x | 4.0x | 20.0x | 10.0x | start 1.0 · loop 3.5" in lines[2]
    assert "8.0x (ceiling) | 4.0x |" in lines[3]
    quick = cli.command_args(cli.COMMANDS[0], quick=True)
    assert quick[-2:] == ["--duration", "20"] and cli.command_args(cli.COMMANDS[4], True).count("--duration") == 1


def test_bench_cli_quick_smoke(tmp_path, monkeypatch, capsys):
    cli = _bench_cli()
    tiny = cli.Command("tiny", ("--engine", "reference", "--scenario", "evade", "--n", "4", "--vehicle", "kinematic",
                                "--seed", "2", "--no-record"), ("--duration", "2"), "a smoke test")
    monkeypatch.setattr(cli, "COMMANDS", [tiny])
    out = tmp_path / "cli.json"
    assert cli.main(["--quick", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["sim_s"] == pytest.approx(2.0) and row["steps"] == 10 and row["wall_s"] > 0
    assert row["engine"]["steps"] == 10 and row["engine"]["rtf"] > 0
    assert "gif_pid" in row and not _alive(row["gif_pid"])  # waited for before the table
    assert {"start", "loop", "figures", "exit", "GIF after return"} <= set(row["breakdown"])
    assert "| `python -m fishuav_swarm.run --engine reference" in capsys.readouterr().out
