"""``python -m fishuav_swarm.run``: outputs, flags and bad-config handling (exit 2, nothing written)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from fishuav_swarm import run

SUMMARY_KEYS = {"scenario", "engine", "n", "seed", "vehicle", "sim_time_s", "wall_time_s", "real_time_factor",
                "reached", "reach_time_s", "captured", "min_separation_m", "msd", "lost_agents", "interrupted"}


def test_reference_run_writes_summary_trajectories_and_resolved_config(tmp_path, capsys):
    out = tmp_path / "run"
    code = run.main(["--engine", "reference", "--scenario", "evade", "--n", "9", "--seed", "3",
                     "--vehicle", "kinematic", "--duration", "4", "--out", str(out), "--quiet", "--no-animation"])
    assert code == 0
    report = (out / "figures" / "report.md").read_text()
    assert "evade" in report and "snapshots.png" in report and (out / "figures" / "timeseries.png").stat().st_size
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["n"] == 9 and summary["seed"] == 3 and summary["scenario"] == "evade"
    assert summary["sim_time_s"] == pytest.approx(4.0)
    assert set(summary["msd"]) == {"target", "attacker"}
    assert set(summary["msd"]["target"]) == {"diffusion", "noncooperative"}
    with open(out / "trajectories.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:9] == ["t", "agent", "role", "x", "y", "z", "vx", "vy", "vz"]
    assert len(rows) == 20 * (9 + 1)  # 20 steps x (9 UAVs + the attacker)
    assert {r["role"] for r in rows} == {"uav", "attacker"}
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    odom0 = {}
    with AnyReader([out / "bag"]) as reader:
        for connection, timestamp, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == "/uav_0/odom":
                p = reader.deserialize(raw, connection.msgtype).pose.pose.position
                odom0[timestamp] = (p.x, p.y, p.z)
    assert counts["/uav_3/cmd_vel"] == 20 and counts["/uav_3/odom"] == 21 and counts["/clock"] == 21
    assert counts["/attacker/odom"] == 21 and counts["/swarm/markers"] == 20
    first = next(r for r in rows if r["agent"] == "0")
    assert odom0[0] == (float(first["x"]), float(first["y"]), float(first["z"]))
    resolved = (out / "config.yaml").read_text()
    assert "ros__parameters" in resolved and "n: 9" in resolved
    # the resolved config reproduces the run
    again = tmp_path / "again"
    assert run.main(["--engine", "reference", "--config", str(out / "config.yaml"), "--vehicle", "kinematic",
                     "--duration", "4", "--out", str(again), "--quiet", "--no-plot"]) == 0
    assert (again / "trajectories.csv").read_text() == (out / "trajectories.csv").read_text()
    assert "captured" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "field"), [
    (["--n", "-3"], "swarm.n"),
    (["--seed", "-1"], "mission.seed"),
    (["--duration", "0"], "--duration"),
])
def test_bad_flag_values_exit_2_naming_the_field_and_write_nothing(tmp_path, capsys, args, field):
    out = tmp_path / "never"
    assert run.main(["--engine", "reference", "--out", str(out), "--quiet", *args]) == 2
    assert field in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(("yaml_body", "field"), [
    ("    swarm:\n      attacker_radius: 0.0\n", "swarm.attacker_radius"),
    ("    swarm:\n      attacker_radus: 10.0\n", "swarm.attacker_radus"),
    ("    swarm:\n      n: many\n", "swarm.n"),
    ("    mission:\n      scenario: picnic\n", "mission.scenario"),
    ("    swarm:\n      combination_rule: majority\n", "swarm.combination_rule"),
    ("    vehicle:\n      mass: -1\n", "vehicle.mass"),
    ("    attacker:\n      start: [1, 2]\n", "attacker.start"),
    ("    flock:\n      n: 3\n", "flock"),
])
def test_bad_config_file_exits_2_naming_the_field(tmp_path, capsys, yaml_body, field):
    config = tmp_path / "bad.yaml"
    config.write_text("/**:\n  ros__parameters:\n" + yaml_body)
    out = tmp_path / "never"
    assert run.main(["--engine", "reference", "--config", str(config), "--out", str(out), "--quiet"]) == 2
    assert field in capsys.readouterr().err
    assert not out.exists()


def test_unreadable_config_and_unknown_scenario_exit_2(tmp_path, capsys):
    assert run.main(["--engine", "reference", "--config", str(tmp_path / "missing.yaml"), "--quiet"]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        run.main(["--scenario", "picnic"])
    assert exc.value.code == 2


def test_help_documents_every_flag():
    result = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--help"], capture_output=True, text=True,
                            check=True, cwd=Path(__file__).parents[1])
    for flag in ("--engine", "--scenario", "--n", "--seed", "--vehicle", "--config", "--out", "--duration"):
        assert flag in result.stdout


@pytest.mark.parametrize("level", ["info", "debug"])
def test_log_level_reaches_every_worker_process(tmp_path, level):
    """Start-up says one world line at info; --log-level debug adds each UAV node's hover line from the
    forked workers, without rcl's or the RMW's debug chatter."""
    proc = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--n", "3", "--duration", "0.4", "--quiet",
                           "--no-plot", "--no-record", "--log-level", level, "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    output = proc.stdout + proc.stderr
    hover_lines = [line for line in output.splitlines() if "in hover at" in line]
    assert len(hover_lines) == (3 if level == "debug" else 0), output[-3000:]
    assert sum("UAVs in hover" in line for line in output.splitlines()) == 1
    assert "[rcl]" not in output and "[rmw_fastrtps" not in output


def test_log_level_rejects_an_unknown_level(capsys):
    with pytest.raises(SystemExit) as exc:
        run.main(["--log-level", "loud"])
    assert exc.value.code == 2 and "--log-level" in capsys.readouterr().err


@pytest.mark.parametrize(("survivors", "lost", "interrupted", "code"), [
    (27, [], False, 0),
    (24, [{"agent": 3, "t": 0.2, "reason": "barrier timeout"}], False, 0),  # a fault the swarm flies through
    (0, [], False, 0),  # every UAV caught: a result
    (0, [{"agent": "attacker", "t": 0.2, "reason": "barrier timeout"}], False, 0),  # attackers are not UAVs
    (0, [{"agent": k, "t": 0.2, "reason": "barrier timeout"} for k in range(4)], False, 1),
    (0, [{"agent": 1, "t": 0.2, "reason": "barrier timeout"}], True, 130),
])
def test_the_exit_code_says_whether_the_graph_flew(survivors, lost, interrupted, code):
    assert run.exit_code({"survivors": survivors, "lost_agents": lost, "interrupted": interrupted}) == code


def test_a_run_that_lost_every_uav_exits_1_and_says_so(tmp_path, capsys, monkeypatch):
    """What the command does with a summary in which no UAV survived and all were lost (a fresh-cache CI run once
    wrote one, every agent lost at t = 0.2 s, and exited 0). The flight is a real reference run; its summary is
    then made the failed graph's."""
    out = tmp_path / "run"
    real_fly = run.fly

    def fly_and_lose_everyone(args, config, out_dir, duration):
        summary = real_fly(args, config, out_dir, duration)
        summary.update(survivors=0, lost_agents=[{"agent": k, "t": 0.2, "reason": "barrier timeout"}
                                                 for k in range(config.swarm.n)])
        return summary

    monkeypatch.setattr(run, "fly", fly_and_lose_everyone)
    code = run.main(["--engine", "reference", "--scenario", "evade", "--n", "4", "--vehicle", "kinematic",
                     "--duration", "1", "--out", str(out), "--quiet", "--no-plot"])
    assert code == 1
    err = capsys.readouterr().err
    assert "every UAV still flying was lost (4 barrier timeouts" in err and str(out) in err
    assert (out / "summary.json").exists()  # the outputs stay
