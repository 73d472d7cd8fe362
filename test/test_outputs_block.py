"""RunWriter (CSV rows formatted in blocks of steps, here or in a child process) writes the bytes of RowWriter (a
value at a time, the oracle).

Both writers get the same ``write_step`` calls: from real reference-engine runs (evade N=27 dynamic, forage
with captures, forage without an attacker, a pack of K=3 attackers with captures, written here and in a
process) and from synthetic steps with the odd values (NaN, ±inf, −0.0, tiny and huge magnitudes, float32 and
integer arrays, fewer attacker estimates than attackers, no attacker, metrics given as None / ints / NumPy
scalars / missing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fishuav_swarm import outputs
from fishuav_swarm.config import load_config
from fishuav_swarm.engine import reference
from fishuav_swarm.engine.reference import run_reference
from fishuav_swarm.outputs import RowWriter, RunWriter

FILES = ("trajectories.csv", "metrics.csv")


class TeeWriter(RunWriter):
    """A RunWriter that also hands every step to a RowWriter in ``<out_dir>/oracle``."""

    block_steps_for_test = outputs.BLOCK_STEPS
    process_for_test = False

    def __init__(self, out_dir: Path, attackers: int = 1, **_options) -> None:
        super().__init__(out_dir, attackers, block_steps=self.block_steps_for_test, process=self.process_for_test)
        self.oracle = RowWriter(Path(out_dir) / "oracle", attackers)

    def write_step(self, *args, **kwargs) -> None:
        super().write_step(*args, **kwargs)
        self.oracle.write_step(*args, **kwargs)

    def close(self) -> None:
        super().close()
        self.oracle.close()


def assert_same_files(out: Path) -> None:
    for name in FILES:
        ours, theirs = (out / name).read_bytes(), (out / "oracle" / name).read_bytes()
        assert ours == theirs, name
        assert theirs.count(b"\n") > 1, name


RUNS = {
    "forage_no_attacker": ("forage", {"swarm": {"n": 30}, "mission": {"seed": 3}}, "kinematic", 4.0, 3),
    "evade_n27_dynamic": ("evade", {"swarm": {"n": 27}, "mission": {"seed": 2}}, "dynamic", 8.0, 25),
    "forage_captures": ("forage", {"swarm": {"n": 12}, "mission": {"seed": 1},
                                   "attacker": {"enabled": True, "speed_ratio": 1.5, "start": [10.0, 10.0, 10.0]}},
                        "kinematic", 12.0, 7),
    "pack_k3_captures": ("pack", {"swarm": {"n": 12}, "mission": {"seed": 4}, "attacker": {"speed_ratio": 1.5}},
                         "kinematic", 10.0, 1),
    "pack_k3_in_a_process": ("pack", {"swarm": {"n": 12}, "mission": {"seed": 4},
                                      "attacker": {"speed_ratio": 1.5}}, "kinematic", 10.0, 4),
}


@pytest.mark.parametrize("case", sorted(RUNS))
def test_block_writer_writes_the_oracles_bytes_on_engine_runs(tmp_path, monkeypatch, case):
    scenario, overrides, vehicle, duration, block = RUNS[case]
    monkeypatch.setattr(TeeWriter, "block_steps_for_test", block)
    monkeypatch.setattr(TeeWriter, "process_for_test", case.endswith("process"))
    monkeypatch.setattr(reference, "RunWriter", TeeWriter)
    summary = run_reference(load_config(scenario, overrides=overrides), vehicle=vehicle, duration=duration,
                            out_dir=tmp_path, show_progress=False, record=False)
    assert_same_files(tmp_path)
    if "captures" in case or "process" in case:
        assert summary["captured"]
    if case.startswith("pack"):
        assert b",-3,attacker," in (tmp_path / "trajectories.csv").read_bytes()


def synthetic_steps(rng: np.random.Generator, attackers: int):
    """Steps with a shrinking fleet and odd values, as ``write_step`` arguments."""
    odd = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-5, 1e-4, 1e16, 1e15, 123456789012345.6, 5e-324,
                    1.7976931348623157e308, 0.1, 2.0, -3.5])
    for step, b in enumerate([5, 5, 4, 2, 1, 3]):
        t = 0.2 * step
        ids = np.sort(rng.choice(40, b, replace=False))

        def block(shape):
            values = rng.normal(0.0, 30.0, shape)
            mask = rng.random(shape) < 0.3
            values[mask] = rng.choice(odd, int(mask.sum()))
            return values

        positions, velocities, w_food = block((b, 3)), block((b, 3)), block((b, 3))
        if step == 0:
            positions[0] = [-0.0, 1e-05, np.inf]
        if step == 2:
            positions[0, 1] = np.nan
            with np.errstate(over="ignore"):
                positions = positions.astype(np.float32)  # the oracle writes a float32 NaN as "nan"
        if step == 3:
            w_food = np.round(np.nan_to_num(w_food)).clip(-100, 100).astype(np.int64)
        known = max(1, attackers if step % 2 else attackers - 1)  # fewer estimates than attackers: empty cells
        w_attacker = block((b, known, 3))
        if attackers == 1 and step == 4:
            w_attacker = w_attacker.reshape(b, 3)
        attacker = None if attackers == 0 or step == 5 else (block((attackers, 3)), block((attackers, 3)))
        if attackers == 1 and step == 1:
            attacker = (attacker[0][0], attacker[1][0])  # (3,) each
        zones = rng.integers(1, 5, b)
        metrics = {c: float(v) for c, v in zip(outputs.METRIC_COLUMNS[1:], block(len(outputs.METRIC_COLUMNS) - 1),
                                               strict=True)}
        metrics["alive"] = b  # an int
        metrics["zone_1"] = np.int64(2)
        metrics["order"] = None
        metrics["union"] = np.float32(np.nan)  # "nan" in the oracle
        metrics["safety"] = np.float64(np.nan)
        metrics.pop("tracking_lag")  # missing: empty
        yield (t, ids, positions, velocities, zones, w_food, w_attacker, attacker, metrics)


def write_with_both(out: Path, attackers: int, steps: list, block_steps: int, process) -> None:
    """``steps`` through RunWriter (into ``out``) and its oracle RowWriter (into ``out/oracle``); the same files."""
    ours = RunWriter(out, attackers, block_steps=block_steps, block_seconds=None, process=process)
    oracle = RowWriter(out / "oracle", attackers)
    for step in steps:
        ours.write_step(*step)
        oracle.write_step(*step)
    ours.close()
    oracle.close()
    assert_same_files(out)


@pytest.mark.parametrize(("attackers", "block_steps", "process"),
                         [(a, b, False) for a in (0, 1, 3) for b in (1, 2, 4, 100)]
                         + [(0, 2, "fork"), (3, 1, "fork"), (0, 2, "spawn"), (3, 1, "spawn")])
def test_block_writer_writes_the_oracles_bytes_on_odd_values(tmp_path, monkeypatch, attackers, block_steps, process):
    if process:  # a forked child where that is safe, else a spawned one: both paths
        monkeypatch.setattr(outputs, "fork_is_safe", lambda: process == "fork")
    rng = np.random.default_rng(attackers * 10 + block_steps)
    steps = list(synthetic_steps(rng, attackers))
    write_with_both(tmp_path, attackers, steps, block_steps, process)
    text = (tmp_path / "oracle" / "trajectories.csv").read_text()
    assert ",nan," in text and ",inf," in text and ",-0.0," in text and "1e-05" in text


@pytest.mark.parametrize(("attackers", "process"), [(0, False), (1, False), (3, False), (3, "fork")])
def test_a_step_without_uavs_writes_only_its_attacker_rows(tmp_path, monkeypatch, attackers, process):
    """Every UAV lost, or none heard from (a ROS run's workers gone): the writers wrote this step's estimates
    with reshape(0, -1, 3), which NumPy refuses; now both write the attacker rows and the metrics row."""
    if process:
        monkeypatch.setattr(outputs, "fork_is_safe", lambda: True)
    steps = list(synthetic_steps(np.random.default_rng(7), attackers))[:2]
    rng = np.random.default_rng(8)
    attacker = (rng.normal(size=(attackers, 3)), rng.normal(size=(attackers, 3))) if attackers else None
    for w_attacker in (np.zeros((0, max(1, attackers), 3)), np.zeros((0, 3)), []):
        steps.append((steps[-1][0] + 0.2, np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros((0, 3)),
                      np.zeros(0, dtype=int), np.zeros((0, 3)), w_attacker, attacker, {"alive": 0}))
    write_with_both(tmp_path, attackers, steps, 2, process)
    rows = (tmp_path / "trajectories.csv").read_text().splitlines()
    last_t = repr(steps[-1][0])
    assert [r.split(",")[2] for r in rows if r.startswith(last_t + ",")] == ["attacker"] * attackers


def test_block_writer_holds_steps_until_the_block_is_full_and_flushes_on_close(tmp_path):
    writer = RunWriter(tmp_path, 1, block_steps=3, block_seconds=None)
    steps = list(synthetic_steps(np.random.default_rng(0), 1))
    lines = []
    for step in steps[:4]:
        writer.write_step(*step)
        writer._metric_file.flush()
        lines.append((tmp_path / "metrics.csv").read_text().count("\n"))
    assert lines == [1, 1, 4, 4]  # the header, then the first block of three
    writer.close()
    assert (tmp_path / "metrics.csv").read_text().count("\n") == 5
    writer.close()  # idempotent
    with pytest.raises(ValueError):
        RunWriter(tmp_path / "bad", block_steps=0)
