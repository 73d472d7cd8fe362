"""The reference run's outputs made by forked processes (issue 16): the bag writer and the figure process.

Oracles: the in-process :class:`EngineBag` (the same messages, in the same order, the same metadata) and the
in-process ``plot_run`` (the same PNG bytes).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fishuav_swarm import run as run_cli
from fishuav_swarm.engine import bag_process
from fishuav_swarm.engine.bag import EngineBag
from fishuav_swarm.engine.reference import run_reference
from fishuav_swarm.viz.figure_process import FigureError, FigureProcess

ROOT = Path(__file__).resolve().parents[1]


def bag_messages(bag_dir: Path) -> list[tuple[str, int, int, bytes]]:
    """Every message of the bag in file order: topic, log time, publish time, data."""
    with open(next(Path(bag_dir).glob("*.mcap")), "rb") as f:
        return [(channel.topic, message.log_time, message.publish_time, bytes(message.data))
                for _, channel, message in make_reader(f).iter_messages(log_time_order=False)]


def fly(tmp_path: Path, name: str, argv: list[str], process: bool, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A reference run with its bag written here or by the child process (checked: the one asked for)."""
    monkeypatch.setenv(bag_process.BAG_PROCESS_ENV, "1" if process else "0")
    monkeypatch.setattr(bag_process, "fork_is_safe", lambda: True)  # pytest may run threads of its own
    opened: list[type] = []
    real = bag_process.open_engine_bag

    def spy(*args, **kwargs):
        bag = real(*args, **kwargs)
        opened.append(type(bag))
        return bag

    monkeypatch.setattr(bag_process, "open_engine_bag", spy)
    args = run_cli.build_parser().parse_args(["--engine", "reference", "--seed", "3", *argv])
    out = tmp_path / name
    run_reference(run_cli.resolve(args), vehicle=args.vehicle, duration=args.duration, out_dir=out,
                  show_progress=False)
    assert opened == [bag_process.EngineBagProcess if process else EngineBag]
    return out


@pytest.mark.parametrize("argv", [
    ["--scenario", "evade", "--n", "8", "--duration", "12"],
    ["--scenario", "pack", "--n", "9", "--duration", "8"],
    ["--scenario", "forest", "--n", "8", "--duration", "6", "--vehicle", "kinematic"],
    ["--scenario", "moving_target", "--n", "8", "--duration", "6"],
], ids=["evade", "pack", "forest", "moving_target"])
def test_bag_from_the_child_process_equals_the_in_process_bag(tmp_path, monkeypatch, argv):
    here = fly(tmp_path, "here", argv, False, monkeypatch)
    child = fly(tmp_path, "child", argv, True, monkeypatch)
    expected = bag_messages(here / "bag")
    assert len(expected) > 100
    assert bag_messages(child / "bag") == expected
    assert (child / "bag" / "metadata.yaml").read_bytes() == (here / "bag" / "metadata.yaml").read_bytes()
    for name in ("trajectories.csv", "metrics.csv"):
        assert (child / name).read_bytes() == (here / name).read_bytes()


def test_the_hold_runs_on_one_thread_beside_the_bag_process_and_the_count_is_restored(tmp_path, monkeypatch):
    import numba

    from fishuav_dynamics import VehicleBatch

    seen: list[int] = []
    real = VehicleBatch.hold

    def hold(self, *args, **kwargs):
        seen.append(numba.get_num_threads())
        return real(self, *args, **kwargs)

    monkeypatch.setattr(VehicleBatch, "hold", hold)
    before = numba.get_num_threads()
    fly(tmp_path, "child", ["--scenario", "evade", "--n", "4", "--duration", "1"], True, monkeypatch)
    assert set(seen) == {1} and numba.get_num_threads() == before
    seen.clear()
    fly(tmp_path, "here", ["--scenario", "evade", "--n", "4", "--duration", "1"], False, monkeypatch)
    assert set(seen) == {before}


def test_open_engine_bag_chooses_the_process_only_where_forking_is_safe(tmp_path, monkeypatch):
    monkeypatch.setenv(bag_process.BAG_PROCESS_ENV, "0")
    bag = bag_process.open_engine_bag(tmp_path / "a", 4.0, np.zeros(3))
    assert isinstance(bag, EngineBag)
    bag.close()
    monkeypatch.setenv(bag_process.BAG_PROCESS_ENV, "1")
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:  # another Python thread runs: a fork could copy a lock it holds
        assert not bag_process.fork_is_safe()
        bag = bag_process.open_engine_bag(tmp_path / "b", 4.0, np.zeros(3))
        assert isinstance(bag, EngineBag)
        bag.close()
    finally:
        release.set()
        other.join()
    bag = bag_process.open_engine_bag(tmp_path / "c", 4.0, np.zeros(3), process=True)
    assert isinstance(bag, bag_process.EngineBagProcess)
    first = bag.close()
    assert bag.close() == first  # idempotent


@pytest.mark.parametrize("options", [{"marker_every": 0}, {"encoder": "fast"}, {"max_pending": 0}])
def test_bad_options_fail_before_anything_is_forked(tmp_path, options):
    with pytest.raises(ValueError, match=next(iter(options))):
        bag_process.EngineBagProcess(tmp_path / "bag", 4.0, np.zeros(3), **options)
    assert not (tmp_path / "bag").exists()


def test_a_failure_in_the_child_is_raised_at_close_and_never_blocks_the_parent(tmp_path):
    bag = bag_process.EngineBagProcess(tmp_path / "bag", 4.0, np.zeros(3))
    state = {key: np.zeros((2, 3)) for key in bag_process.STATE_COLUMNS}
    bag.write_state(0.0, np.array([0, 1]), state, None)
    bag.write_decisions(0.0, np.array([0, 1]), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2, dtype=int),
                        np.zeros((3, 3), dtype=bool), np.zeros((2, 3)), None, None)  # adjacency of 3 for 2 UAVs
    for step in range(1, 400):  # the child drains what comes after its failure: these sends never block
        bag.write_state(0.2 * step, np.array([0, 1]), state, None)
    with pytest.raises(RuntimeError, match="adjacency must be"):
        bag.close()


def test_the_child_closes_the_bag_when_its_parent_dies(tmp_path):
    script = textwrap.dedent(f"""
        import os, numpy as np
        from fishuav_swarm.engine.bag_process import EngineBagProcess, STATE_COLUMNS
        bag = EngineBagProcess({str(tmp_path / "bag")!r}, 4.0, np.zeros(3))
        state = {{key: np.zeros((3, 3)) for key in STATE_COLUMNS}}
        for step in range(50):
            bag.write_state(0.2 * step, np.arange(3), state, None)
        print(bag.pid, flush=True)
        os.kill(os.getpid(), 9)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    child = int(proc.stdout.split()[0])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and Path(f"/proc/{child}").exists():
        time.sleep(0.05)
    assert not Path(f"/proc/{child}").exists(), "the bag process outlived its parent"
    messages = bag_messages(tmp_path / "bag")
    assert sum(topic == "/uav_2/odom" for topic, *_ in messages) == 50  # all of it, then closed
    assert (tmp_path / "bag" / "metadata.yaml").exists()


# ------------------------------------------------------------------------------------------------ figures


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("figures") / "run"
    args = run_cli.build_parser().parse_args(["--engine", "reference", "--scenario", "evade", "--n", "8",
                                              "--seed", "2", "--duration", "10"])
    run_reference(run_cli.resolve(args), vehicle=args.vehicle, duration=args.duration, out_dir=out,
                  show_progress=False, record=False)
    return out


def test_the_figure_process_draws_the_in_process_figures(run_dir, tmp_path):
    from fishuav_swarm.viz.plot import plot_run

    messages: list[str] = []
    figures = FigureProcess(messages.append)
    written = figures.plot(run_dir, "off")
    assert written is not None and written[-1].name == "report.md"
    assert figures.tailed is False  # no run directory given: the files are read
    drawn = {p.name: p.read_bytes() for p in written}
    reference = {p.name: p.read_bytes() for p in plot_run(run_dir, tmp_path / "here", animation="off")}
    assert drawn.keys() == reference.keys()
    for name in drawn:
        if name.endswith(".png"):
            assert drawn[name] == reference[name], name
    with pytest.raises(ChildProcessError):
        os.waitpid(figures.pid, os.WNOHANG)  # reaped


def test_a_failing_plot_raises_the_childs_message(tmp_path):
    from fishuav_swarm.viz.plot import NotARunError, plot_run

    with pytest.raises(NotARunError) as here:
        plot_run(tmp_path, animation="off")
    with pytest.raises(FigureError) as child:
        FigureProcess(lambda message: None).plot(tmp_path, "off")
    assert str(child.value) == str(here.value)


def test_a_killed_figure_process_means_plot_here_and_cancel_ends_the_child(run_dir):
    figures = FigureProcess(lambda message: None)
    os.kill(figures.pid, signal.SIGKILL)
    assert figures.plot(run_dir, "off") is None  # the caller draws them itself
    idle = FigureProcess(lambda message: None)
    idle.cancel()
    idle.cancel()
    with pytest.raises(ChildProcessError):
        os.waitpid(idle.pid, os.WNOHANG)


def test_the_run_command_prints_once_and_ctrl_c_keeps_bag_csvs_and_figures(tmp_path):
    """SIGINT to the whole process group (a Ctrl-C) during the flight: exit 130, every output written, the
    bag complete and readable, the figures drawn, no process of the command left, nothing printed twice."""
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "FISHUAV_CONFIG_DIR": str(ROOT / "config")}
    proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--scenario",
                             "evade", "--n", "8", "--seed", "2", "--out", str(out), "--animation", "off"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        rows = (out / "trajectories.csv").read_text().count("\n") if (out / "trajectories.csv").exists() else 0
        if rows > 8 * 60:  # a few block writes in
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    steps = summary["steps"]  # the Ctrl-C may land between a step and its outputs: one step less written
    messages = bag_messages(out / "bag")
    commands = sum(topic == "/uav_0/cmd_vel" for topic, *_ in messages)
    assert steps - 1 <= commands <= steps
    assert commands <= sum(topic == "/uav_0/odom" for topic, *_ in messages) <= commands + 1  # + the start state
    rows = (out / "trajectories.csv").read_text().count("\n") - 1  # the UAVs' and the attacker's per step
    assert rows % 9 == 0 and steps - 1 <= rows // 9 <= steps
    assert (out / "figures" / "snapshots.png").exists() and (out / "figures" / "report.md").exists()
    assert stdout.count("run directory") == 1 and stdout.count("figures and report") == 1, stdout
    time.sleep(0.2)
    left = subprocess.run(["pgrep", "-s", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes of the command left: {left}"


# ------------------------------------------------------------------------------------------------ the CSV tail


def run_data_equal(a, b) -> bool:
    """Every field of two RunData: arrays by dtype, shape and value (NaN = NaN), the rest by ==."""
    import dataclasses

    def same(x, y) -> bool:
        if isinstance(x, dict) and isinstance(y, dict):
            return x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            return (x.dtype == y.dtype and x.shape == y.shape
                    and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"))
        return x == y
    return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a) if f.name != "obstacles")


def copy_in_pieces(source: Path, target: Path, seed: int, after_each=None) -> None:
    """Write ``source``'s CSVs into ``target`` as a run does (headers and config.yaml first), in random pieces
    that cut lines and line ends anywhere; ``after_each()`` runs between pieces."""
    rng = np.random.default_rng(seed)
    target.mkdir(exist_ok=True)
    data = {name: (source / name).read_bytes() for name in ("trajectories.csv", "metrics.csv")}
    files = {name: open(target / name, "wb") for name in data}
    try:
        for name, blob in data.items():
            header = blob.index(b"\n") + 1
            files[name].write(blob[:header])
            files[name].flush()
            data[name] = blob[header:]
        for name in ("summary.json", "config.yaml"):
            (target / name).write_bytes((source / name).read_bytes())
        offsets = dict.fromkeys(data, 0)
        while any(offsets[name] < len(blob) for name, blob in data.items()):
            for name, blob in data.items():
                size = int(rng.integers(1, 4000))
                files[name].write(blob[offsets[name]:offsets[name] + size])
                files[name].flush()
                offsets[name] += size
            if after_each is not None:
                after_each()
    finally:
        for f in files.values():
            f.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tail_parses_what_load_run_reads(run_dir, tmp_path, seed):
    from fishuav_swarm.viz.plot import load_run
    from fishuav_swarm.viz.run_tail import RunTail

    tail = RunTail(tmp_path / "run")
    copy_in_pieces(run_dir, tmp_path / "run", seed, tail.poll)
    tables = tail.tables()
    assert tables is not None, tail.failed
    assert run_data_equal(load_run(tmp_path / "run", tables), load_run(tmp_path / "run"))
    assert len(tail._trajectories.blocks) > 5  # parsed as it grew, not at the end


def test_the_tail_with_crlf_lines_and_a_half_written_last_row(run_dir, tmp_path):
    from fishuav_swarm.viz.plot import load_run
    from fishuav_swarm.viz.run_tail import RunTail

    source = tmp_path / "source"
    source.mkdir()
    for name in ("summary.json", "config.yaml"):
        (source / name).write_bytes((run_dir / name).read_bytes())
    for name in ("trajectories.csv", "metrics.csv"):
        text = (run_dir / name).read_bytes().replace(b"\n", b"\r\n")
        (source / name).write_bytes(text[:-37])  # a killed run: its last row cut short
    tail = RunTail(tmp_path / "run")
    copy_in_pieces(source, tmp_path / "run", 5, tail.poll)
    tables = tail.tables()
    assert tables is not None, tail.failed
    assert run_data_equal(load_run(tmp_path / "run", tables), load_run(tmp_path / "run"))


def test_the_tail_never_reads_an_earlier_runs_files_and_gives_up_on_a_shortened_file(run_dir, tmp_path):
    from fishuav_swarm.viz.plot import load_run
    from fishuav_swarm.viz.run_tail import RunTail

    out = tmp_path / "run"
    out.mkdir()
    for name in ("trajectories.csv", "metrics.csv", "summary.json", "config.yaml"):
        (out / name).write_bytes((run_dir / name).read_bytes())  # an earlier run in the same directory
    old = time.time_ns() - 10**9
    os.utime(out / "config.yaml", ns=(old, old))
    tail = RunTail(out)
    tail.poll()
    assert tail._trajectories.offset == 0  # not this run's files
    for name in ("trajectories.csv", "metrics.csv"):  # this run truncates them, as the run writer does
        (out / name).write_bytes(b"")
    copy_in_pieces(run_dir, out, 3, tail.poll)
    tables = tail.tables()
    assert tables is not None and run_data_equal(load_run(out, tables), load_run(out))

    shortened = RunTail(tmp_path / "again")
    copy_in_pieces(run_dir, tmp_path / "again", 4, shortened.poll)
    blob = (tmp_path / "again" / "trajectories.csv").read_bytes()
    (tmp_path / "again" / "trajectories.csv").write_bytes(blob[: len(blob) // 2])
    assert shortened.tables() is None and "shortened" in shortened.failed


def test_the_figure_process_tails_a_run_written_after_it_started(tmp_path):
    from fishuav_swarm.viz.plot import plot_run

    out = tmp_path / "run"
    figures = FigureProcess(lambda message: None, out)
    args = run_cli.build_parser().parse_args(["--engine", "reference", "--scenario", "chase", "--n", "8",
                                              "--seed", "4", "--duration", "20"])
    run_reference(run_cli.resolve(args), vehicle=args.vehicle, duration=args.duration, out_dir=out,
                  show_progress=False, record=False)
    written = figures.plot(out, "off")
    assert figures.tailed is True  # the CSVs were parsed while the run wrote them
    reference = plot_run(out, tmp_path / "here", animation="off")
    assert [p.name for p in written] == [p.name for p in reference]
    for mine, theirs in zip(written, reference, strict=True):
        if mine.suffix == ".png":
            assert mine.read_bytes() == theirs.read_bytes(), mine.name


def test_large_fleets_format_their_csvs_in_a_child_process(monkeypatch):
    from fishuav_swarm.engine import reference

    monkeypatch.delenv(reference.CSV_PROCESS_ENV, raising=False)
    monkeypatch.setattr(reference, "fork_is_safe", lambda: True)
    assert not reference.csv_process(reference.CSV_PROCESS_MIN_AGENTS - 1)
    assert reference.csv_process(reference.CSV_PROCESS_MIN_AGENTS)
    monkeypatch.setattr(reference, "fork_is_safe", lambda: False)
    assert not reference.csv_process(1000)  # no spawned child by default: its start-up costs ~1 s
    monkeypatch.setenv(reference.CSV_PROCESS_ENV, "1")
    assert reference.csv_process(3)
    monkeypatch.setenv(reference.CSV_PROCESS_ENV, "0")
    assert not reference.csv_process(1000)
