"""``python -m fishuav_swarm.sweep``: grids on Dask (embedded LocalCluster, a real scheduler + workers), resume
after a kill, failing runs, bad ``--set``, equality with ``fishuav_swarm.run``; the swarm-shape metrics."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from fishuav_swarm import run, sweep
from fishuav_swarm.core import graph, lattice, metrics
from fishuav_swarm.outputs import METRIC_COLUMNS

REPO = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).with_name("dask")
QUICK = ["--scenario", "evade", "--vehicle", "kinematic", "--quiet"]  # short kinematic runs
VOLATILE = {"wall_time_s", "real_time_factor"}  # the only summary keys two equal runs may differ in


def log_records(sweep_dir: Path) -> list[dict]:
    """The run log's records (a line a kill cut short is no record)."""
    out = []
    for line in (sweep_dir / sweep.LOG_NAME).read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(line))
    return out


def csv_rows(sweep_dir: Path) -> list[dict]:
    return sweep.read_csv(sweep_dir / sweep.CSV_NAME)


def stable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in VOLATILE}


# --- the swarm-shape metrics -------------------------------------------------------------------------------------

def test_polarisation_and_order():
    aligned = np.array([[1.0, 0, 0], [2.0, 0, 0], [0.5, 0, 0]])
    assert metrics.polarisation(aligned) == pytest.approx(1.0)
    assert metrics.order(aligned) == pytest.approx(1.0)
    opposed = np.array([[1.0, 0, 0], [-3.0, 0, 0]])
    assert metrics.polarisation(opposed) == pytest.approx(0.0)
    assert metrics.order(opposed) == pytest.approx(-1.0)
    velocities = np.random.default_rng(3).normal(size=(12, 3))
    unit = velocities / np.linalg.norm(velocities, axis=1, keepdims=True)
    pairwise = np.mean([unit[i] @ unit[j] for i in range(12) for j in range(12) if i != j])
    assert metrics.order(velocities) == pytest.approx(pairwise, rel=1e-12)
    assert metrics.polarisation(velocities) == pytest.approx(np.linalg.norm(unit.mean(axis=0)), rel=1e-12)
    # agents at rest have no heading: left out; none moving -> nan
    with_rest = np.vstack([velocities, np.zeros((3, 3))])
    assert metrics.order(with_rest) == pytest.approx(metrics.order(velocities), rel=1e-12)
    assert math.isnan(metrics.polarisation(np.zeros((4, 3)))) and math.isnan(metrics.order(aligned[:1]))


def test_union_counts_components_of_the_radio_graph():
    assert metrics.union(np.ones((5, 5), dtype=bool) & ~np.eye(5, dtype=bool)) == 1.0
    assert metrics.union(np.zeros((5, 5), dtype=bool)) == 0.0  # 5 isolated nodes: 1 - 4/4
    two = np.zeros((5, 5), dtype=bool)
    for i, j in [(0, 1), (1, 2), (3, 4)]:
        two[i, j] = two[j, i] = True
    assert metrics.union(two) == pytest.approx(1 - 1 / 4)
    assert metrics.union(np.zeros((1, 1), dtype=bool)) == 1.0 and math.isnan(metrics.union(np.zeros((0, 0))))
    positions = np.concatenate([lattice.initial_positions(20, 6.0, 0.3, seed=1),
                                lattice.initial_positions(20, 6.0, 0.3, seed=2) + 300.0])
    adjacency = graph.diffusion_graph(positions, 9.0, 3)
    from scipy.sparse.csgraph import connected_components

    components = connected_components(adjacency, directed=False)[0]
    assert metrics.union(adjacency) == pytest.approx(1 - (components - 1) / 39)


def test_safety_is_the_fraction_of_pairs_closer_than_two_capture_radii():
    rng = np.random.default_rng(5)
    positions = rng.uniform(0, 10, size=(40, 3))
    for r_cap in (0.5, 1.0, 2.5):
        close = sum(np.linalg.norm(a - b) < 2 * r_cap for a, b in combinations(positions, 2))
        assert metrics.safety(positions, r_cap) == pytest.approx(close / (40 * 39 / 2), abs=1e-15)
    assert metrics.safety(np.zeros((3, 3)), 1.0) == 1.0 and math.isnan(metrics.safety(np.zeros((1, 3)), 1.0))
    assert METRIC_COLUMNS[-4:] == ["order", "polarisation", "union", "safety"]


# --- parsing and statistics --------------------------------------------------------------------------------------

def test_seeds_values_and_intervals():
    assert sweep.parse_seeds("0:4") == [0, 1, 2, 3] and sweep.parse_seeds("0:6:2,9") == [0, 2, 4, 9]
    assert sweep.parse_seeds([3, 1]) == [1, 3] and sweep.format_seeds(list(range(5, 45))) == "5:45"
    for bad in ("a", "3:1", "-1", "1,1", "0:4:0"):
        with pytest.raises(sweep.PlanError):
            sweep.parse_seeds(bad)
    assert sweep.parse_set("world.wind.mean=[1,0,0],[0, 2, 0]") == ("world.wind.mean", [[1, 0, 0], [0, 2, 0]])
    assert sweep.parse_set("vehicle.linear_drag=1e-3,0.1") == ("vehicle.linear_drag", [0.001, 0.1])
    assert sweep.parse_set("swarm.target_estimator=position,constant_velocity")[1] == ["position",
                                                                                       "constant_velocity"]
    mean, half, n = sweep.student_t([1.0, 2.0, 3.0, None])
    assert (mean, n) == (2.0, 3) and half == pytest.approx(4.302652729911275 / math.sqrt(3))
    assert sweep.wilson(0, 10) == pytest.approx((0.0, 0.0, 0.2775327998628899))
    rate, low, high = sweep.wilson(7, 20)
    assert (rate, low, high) == pytest.approx((0.35, 0.1812, 0.5671), abs=1e-4)


@pytest.mark.parametrize("bad, named", [
    ("attacker.speedratio=1.0", "attacker.speedratio"),  # unknown key
    ("attacker.speed_ratio=0.8,-1", "attacker.speed_ratio"),  # a bad value among good ones
    ("swarm.n=9,0", "swarm.n"),
    ("wind.gust_std=1", "wind"),  # unknown block
    ("mission.seed=3", "--seeds"),
    ("swarm.n=", "--set"),
])
def test_bad_set_exits_2_before_anything_runs(tmp_path, capsys, bad, named):
    out = tmp_path / "sweep"
    assert sweep.main([*QUICK, "--set", bad, "--out", str(out)]) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()


def test_a_cell_that_breaks_a_cross_check_is_named(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert sweep.main([*QUICK, "--set", "swarm.n=4,9", "--set", "swarm.liar=5", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "swarm.n=4, swarm.liar=5" in err and "swarm.liar" in err and not out.exists()


# --- sweeps ------------------------------------------------------------------------------------------------------

def test_local_cluster_grid_rows_table_figures_and_equality_with_run(tmp_path):
    out = tmp_path / "grid"
    argv = [*QUICK, "--seeds", "0:3", "--set", "attacker.speed_ratio=0.8,1.4", "--set", "swarm.n=5,8",
            "--duration", "3", "--workers", "2", "--out", str(out)]
    assert sweep.main(argv) == 0
    rows = csv_rows(out)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows)
    assert {(r["attacker.speed_ratio"], r["swarm.n"], r["seed"]) for r in rows} == {
        (c, n, s) for c in (0.8, 1.4) for n in (5, 8) for s in (0, 1, 2)}
    assert {r["n"] for r in rows} == {5, 8} and all(r["sim_time_s"] == pytest.approx(3.0) for r in rows)
    assert all(0.0 <= r["swarm_shape.union"] <= 1.0 and r["swarm_shape.safety"] == 0.0 for r in rows)
    assert len({r["worker"] for r in rows}) == 2  # both LocalCluster workers ran some
    table = (out / "table.md").read_text()
    assert "Student-t" in table and "Wilson" in table
    assert len([line for line in table.splitlines() if line.startswith("| 0.8 |") or line.startswith("| 1.4 |")]) == 4
    for name in ("vs_attacker.speed_ratio.png", "vs_swarm.n.png", "success_heatmap.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    # the plan file reruns it: everything is in the log, nothing runs (no cluster is even started)
    plan = (out / "sweep.yaml").read_text()
    assert "attacker.speed_ratio: [0.8, 1.4]" in plan and "seeds: 0:3" in plan
    before = (out / sweep.LOG_NAME).read_text()
    assert sweep.main(["--plan", str(out / "sweep.yaml"), "--quiet"]) == 0
    assert (out / sweep.LOG_NAME).read_text() == before
    (out / "table.md").unlink()
    assert sweep.main(["report", str(out)]) == 0 and (out / "table.md").read_text() == table
    # a sweep row is fishuav_swarm.run's summary for the same seed and configuration, bit for bit
    single = tmp_path / "single"
    assert run.main(["--engine", "reference", "--scenario", "evade", "--n", "8", "--seed", "1", "--vehicle",
                     "kinematic", "--duration", "3", "--out", str(single), "--quiet", "--no-plot",
                     "--no-record", "--config", str(write_params(tmp_path, "attacker:\n  speed_ratio: 1.4\n"))]) == 0
    expected = json.loads((single / "summary.json").read_text())
    record = next(r for r in log_records(out) if r["seed"] == 1 and r["cell"] == {"attacker.speed_ratio": 1.4,
                                                                                   "swarm.n": 8})
    assert stable(record["summary"]) == stable(expected)
    row = next(r for r in rows if r["key"] == record["key"])
    flat = sweep.flatten(stable(expected))
    assert {k: row[k] for k in flat} == flat
    assert expected["swarm_shape"]["order"] is not None
    with open(single / "metrics.csv") as f:
        header = next(csv.reader(f))
    assert header == METRIC_COLUMNS


def write_params(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "params.yaml"
    indented = "".join(f"    {line}\n" for line in body.splitlines())
    path.write_text(f"/**:\n  ros__parameters:\n{indented}")
    return path


@contextlib.contextmanager
def started(argv: list[str], **kwargs):
    """A process of this test, ended (its whole session: it may have children) afterwards."""
    proc = subprocess.Popen(argv, cwd=REPO, stdin=subprocess.DEVNULL, start_new_session=True, **kwargs)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def test_a_real_scheduler_and_two_workers_through_scheduler(tmp_path):
    scheduler_file = tmp_path / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    with started([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                  "--scheduler-file", str(scheduler_file)], **quiet):
        wait_for(scheduler_file.exists, 60, "the dask scheduler")
        address = json.loads(scheduler_file.read_text())["address"]
        worker = [str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard",
                  "--local-directory", str(tmp_path / "dask")]
        with started(worker, **quiet), started(worker, **quiet):
            from distributed import Client

            with Client(address, timeout="30s") as client:
                client.wait_for_workers(2, timeout=60)
                workers = set(client.scheduler_info()["workers"])
            out = tmp_path / "remote"
            assert sweep.main([*QUICK, "--seeds", "0:2", "--set", "swarm.n=4,6", "--duration", "2",
                               "--scheduler", address, "--out", str(out)]) == 0
    rows = csv_rows(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert {r["worker"] for r in rows} <= workers


def test_a_killed_sweep_resumes_with_nothing_run_twice(tmp_path):
    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "fishuav_swarm.sweep", *QUICK, "--seeds", "0:8", "--set", "swarm.n=9",
            "--duration", "40", "--workers", "1", "--out", str(out)]
    with started(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) as proc:
        log = out / sweep.LOG_NAME
        wait_for(lambda: log.exists() and len(log.read_text().splitlines()) >= 2 or proc.poll() is not None, 120,
                 "two finished runs")
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its cluster and its worker, mid-run
    first = log_records(out)
    assert 2 <= len(first) < 8, "the sweep finished before it could be killed: make the runs longer"
    with open(log, "a") as f:
        f.write('{"key": "torn')  # a line the kill cut short
    assert sweep.main([*QUICK, "--seeds", "0:8", "--set", "swarm.n=9", "--duration", "40", "--workers", "1",
                       "--out", str(out)]) == 0
    records = log_records(out)
    counts = Counter(r["key"] for r in records)
    assert len(counts) == 8 and set(counts.values()) == {1}  # every run once, none repeated
    assert records[:len(first)] == first  # the runs before the kill are kept as they were
    assert sorted(r["seed"] for r in csv_rows(out)) == list(range(8))


def test_a_failing_run_is_recorded_and_the_sweep_completes(tmp_path, monkeypatch):
    from distributed import LocalCluster

    real_fly = run.fly

    def fly(args, config, out_dir, duration):
        if config.mission.seed == 1:
            raise RuntimeError("boom in seed 1")
        return real_fly(args, config, out_dir, duration)

    monkeypatch.setattr(run, "fly", fly)
    out = tmp_path / "failing"
    argv = [*QUICK, "--seeds", "0:3", "--set", "swarm.n=4", "--duration", "1", "--out", str(out)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        assert sweep.main([*argv, "--scheduler", cluster.scheduler_address]) == 0
        rows = {r["seed"]: r for r in csv_rows(out)}
        assert rows[0]["status"] == rows[2]["status"] == "ok"
        assert rows[1]["status"] == "error" and "RuntimeError: boom in seed 1" in rows[1]["error"]
        assert "boom in seed 1" in next(r for r in log_records(out) if r["seed"] == 1)["traceback"]
        assert "| 4 | 3 | 1 |" in (out / "table.md").read_text()  # 3 runs, 1 failed
        # recorded: a re-run does not fly it again; --retry-failed does (and only it)
        assert sweep.main([*argv, "--scheduler", cluster.scheduler_address]) == 0
        assert len(log_records(out)) == 3
        monkeypatch.setattr(run, "fly", real_fly)
        assert sweep.main([*argv, "--scheduler", cluster.scheduler_address, "--retry-failed"]) == 0
    records = log_records(out)
    assert len(records) == 4 and records[-1]["seed"] == 1 and records[-1]["status"] == "ok"
    assert all(r["status"] == "ok" for r in csv_rows(out))


def test_ros_engine_runs_get_their_own_domain_ids(tmp_path):
    """Two concurrent ROS graphs (layout single) on two workers: distinct domain ids, the reference's results."""
    base = 60 + os.getpid() % 38  # a pool of 3 ids of this test (DDS hygiene: conftest's own id is elsewhere too)
    out = tmp_path / "ros"
    common = [*QUICK, "--seeds", "0:2", "--set", "swarm.n=3", "--duration", "1"]
    assert sweep.main([*common, "--engine", "ros", "--layout", "single", "--domain-ids", f"{base}:{base + 3}",
                       "--workers", "2", "--out", str(out)]) == 0
    records = sorted(log_records(out), key=lambda r: r["seed"])
    assert [r["status"] for r in records] == ["ok", "ok"], [r.get("error") for r in records]
    first, second = records
    assert first["domain_id"] != second["domain_id"] or first["finished_at"] <= second["started_at"] \
        or second["finished_at"] <= first["started_at"]
    assert all(base <= r["domain_id"] < base + 3 for r in records)
    for record in records:
        config = sweep.expand(sweep.Plan(scenario="evade", vehicle="kinematic", duration=1.0,
                                         seeds=[record["seed"]], sets={"swarm.n": [3]}, out=str(out)))[0].config
        from fishuav_swarm.engine.reference import run_reference

        reference = run_reference(config, vehicle="kinematic", duration=1.0, show_progress=False)
        for key in ("captured", "reach_time_s", "min_separation_m", "msd", "swarm_shape", "survivors"):
            assert record["summary"][key] == reference[key], key
