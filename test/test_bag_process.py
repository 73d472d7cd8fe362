"""What the engine hands its bag (issue 16): raw vehicle rows, the graph's edge list, one pipe message a step.

Oracles: ``take(ids).world()`` in the engine's process (``reference._bag_state_oracle``), the adjacency matrix
(``engine.bag._edges_oracle`` of it) and the in-process :class:`EngineBag` fed call by call; the bags are compared
message by message (topic, times, bytes) and by their metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fishuav_dynamics import KinematicBatch, VehicleBatch
from fishuav_dynamics.core.params import QuadrotorParams
from fishuav_swarm import run as run_cli
from fishuav_swarm.engine import bag as engine_bag
from fishuav_swarm.engine import bag_process, reference
from fishuav_swarm.engine.bag import EngineBag
from fishuav_swarm.engine.reference import ReferenceEngine, StepRecord, run_reference


def bag_messages(bag_dir: Path) -> list[tuple[str, int, int, int, bytes]]:
    """Every message of the bag in file order: topic, log time, publish time, sequence, data."""
    with open(next(Path(bag_dir).glob("*.mcap")), "rb") as f:
        return [(channel.topic, message.log_time, message.publish_time, message.sequence, bytes(message.data))
                for _, channel, message in make_reader(f).iter_messages(log_time_order=False)]


def same_bags(a: Path, b: Path) -> None:
    expected = bag_messages(a)
    assert len(expected) > 20
    assert bag_messages(b) == expected
    assert (a / "metadata.yaml").read_bytes() == (b / "metadata.yaml").read_bytes()


def config_of(argv: list[str]):
    args = run_cli.build_parser().parse_args(["--engine", "reference", "--seed", "2", *argv])
    return args, run_cli.resolve(args)


# ------------------------------------------------------------------------------------------- the edge list


def random_adjacency(rng: np.random.Generator, n: int, density: float) -> np.ndarray:
    upper = np.triu(rng.random((n, n)) < density, 1)
    return upper | upper.T


@pytest.mark.parametrize("argv", [
    ["--scenario", "evade", "--n", "27", "--duration", "30"],  # UAVs are caught: the rows shrink
    ["--scenario", "forest_evade", "--n", "12", "--duration", "8"],  # occlusion drops links
    ["--scenario", "pack", "--n", "9", "--duration", "6", "--drop-rate", "0.3"],
    ["--scenario", "forage", "--n", "300", "--duration", "2", "--vehicle", "kinematic"],
], ids=["evade", "forest_evade", "pack_drops", "forage300"])
def test_the_engines_links_are_the_edges_of_its_adjacency(argv):
    args, config = config_of(argv)
    engine = ReferenceEngine(config, args.vehicle)
    sizes = set()
    for _ in range(int(round(args.duration / config.swarm.dt))):
        record = engine.step()
        n = len(record.ids)
        sizes.add(n)
        edges = record.edges()
        assert edges.dtype == np.int64 and edges.shape[1] == 2
        assert np.array_equal(edges, engine_bag._edges_oracle(record.adjacency, n))
        assert np.array_equal(engine_bag._checked_edges(edges, n), edges)
        if not engine.alive.any():
            break
    assert sizes


def test_a_record_without_links_has_no_edges():
    record = StepRecord(step=0, t=0.0, ids=np.arange(2), positions=np.zeros((2, 3)), velocities=np.zeros((2, 3)),
                        commands=np.zeros((2, 3)), zone=np.ones(2, int), w_food=np.zeros((2, 3)),
                        w_attacker=np.zeros((2, 0, 3)), attacker_position=None, attacker_velocity=None, metrics={})
    assert record.edges() is None
    record.links = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert record.edges().shape == (0, 2)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 127, 128, 129, 300])
def test_checked_edges_take_every_oracle_output_and_refuse_the_rest(n):
    rng = np.random.default_rng(n)
    for density in (0.0, 0.05, 0.5, 1.0):
        adjacency = random_adjacency(rng, n, density)
        oracle = engine_bag._edges_oracle(adjacency, n)
        for given in (oracle, oracle.astype(np.int32), oracle.astype(np.uint16) if n < 2**16 else oracle):
            checked = engine_bag._checked_edges(given, n)
            assert checked.dtype == np.int64 and np.array_equal(checked, oracle)
        if len(oracle) >= 2:
            bad = [oracle[::-1], np.concatenate([oracle, oracle[-1:]]), oracle[:, ::-1], oracle + n,
                   oracle - oracle.max() - 1, oracle.astype(float), oracle.reshape(-1)]
            for edges in bad:
                with pytest.raises(ValueError, match="edges must be"):
                    engine_bag._checked_edges(edges, n)


# ------------------------------------------------------------------------------------------- vehicle rows


@pytest.mark.parametrize("mode", ["reduced", "thesis_full", "full"])
def test_world_from_rows_is_take_world(mode):
    rng = np.random.default_rng(7)
    params = QuadrotorParams(mode=mode)
    vehicles = VehicleBatch.hover(params, rng.normal(size=(9, 3)) * 10)
    vehicles.hold(rng.normal(size=(9, 3)), 0.2)
    kinematic = KinematicBatch.hover(params, rng.normal(size=(9, 3)))
    kinematic.hold(rng.normal(size=(9, 3)), 0.2)
    for batch in (vehicles, kinematic):
        for rows in (np.arange(9), np.array([0, 3, 8]), np.array([5]), np.array([], dtype=np.int64)):
            rows_state = batch.world_rows(rows)
            expected = batch.take(rows).world()
            got = engine_bag.world_from_rows(rows_state)
            assert got.keys() == expected.keys()
            for key in expected:
                assert got[key].dtype == expected[key].dtype
                assert np.array_equal(got[key], expected[key]) and np.array_equal(np.signbit(got[key]),
                                                                                  np.signbit(expected[key]))


# ------------------------------------------------------------------------------------------- whole bags


def _fly(tmp_path: Path, name: str, argv: list[str], monkeypatch: pytest.MonkeyPatch, *, process: bool,
         oracle: bool) -> Path:
    """A reference run; ``oracle``: its bag fed as before (the world() columns from the engine's process, the
    adjacency matrix), else as now (raw rows, edge list); ``process``: written by the child or here."""
    with monkeypatch.context() as patch:
        patch.setenv(bag_process.BAG_PROCESS_ENV, "1" if process else "0")
        patch.setattr(bag_process, "fork_is_safe", lambda: True)  # pytest may run threads of its own
        if oracle:
            patch.setattr(reference, "_bag_state", reference._bag_state_oracle)
            patch.setattr(StepRecord, "edges", lambda self: None)
        args, config = config_of(argv)
        out = tmp_path / name
        run_reference(config, vehicle=args.vehicle, duration=args.duration, out_dir=out, show_progress=False)
    return out


@pytest.mark.parametrize("argv", [
    ["--scenario", "evade", "--n", "10", "--duration", "16"],
    ["--scenario", "pack", "--n", "9", "--duration", "6"],
    ["--scenario", "forest_evade", "--n", "8", "--duration", "5"],
    ["--scenario", "forage", "--n", "150", "--duration", "2", "--vehicle", "kinematic"],
], ids=["evade", "pack", "forest_evade", "forage150"])
def test_the_bag_fed_raw_rows_and_edges_equals_the_bag_fed_columns_and_adjacency(tmp_path, monkeypatch, argv):
    before = _fly(tmp_path, "before", argv, monkeypatch, process=False, oracle=True)
    for process in (True, False):
        now = _fly(tmp_path, f"now_{process}", argv, monkeypatch, process=process, oracle=False)
        same_bags(before / "bag", now / "bag")
        for name in ("trajectories.csv", "metrics.csv"):
            assert (now / name).read_bytes() == (before / name).read_bytes()


def _calls(rng: np.random.Generator):
    """A random sequence of bag calls over shrinking fleets (9 UAVs to none), two attackers; each call in both
    forms: (name, args, kwargs) as now (rows, edges) and as before (columns, adjacency)."""
    params = QuadrotorParams(mode="reduced")
    vehicles = VehicleBatch.hover(params, rng.normal(size=(9, 3)) * 20)
    ids = np.arange(9)
    for step, alive in enumerate([9, 9, 8, 5, 5, 2, 1, 1, 0, 0]):
        ids = ids[:alive]
        n, t = len(ids), 0.2 * step
        attacker = (rng.normal(size=(2, 3)), rng.normal(size=(2, 3)))
        vehicles.hold(rng.normal(size=(9, 3)), 0.2)
        rows = vehicles.world_rows(ids)
        yield ("vehicles", (t, ids, rows, attacker), {}), ("state", (t, ids, vehicles.take(ids).world(), attacker), {})
        adjacency = random_adjacency(rng, n, 0.4)
        positions = vehicles.take(ids).world()["position"]
        common = (t, ids, rng.normal(size=(n, 3)), positions, rng.integers(1, 5, n))
        rest = (rng.normal(size=(n, 3)), rng.normal(size=(n, 2, 3)), attacker[0], rng.normal(size=3),
                rng.normal(size=3) * 50)
        yield (("decisions", (*common, None, *rest), {"edges": engine_bag._edges_oracle(adjacency, n)}),
               ("decisions", (*common, adjacency, *rest), {}))


@pytest.mark.parametrize("end_with_decisions", [True, False])
def test_the_child_fed_in_one_message_a_step_writes_the_bag_fed_call_by_call(tmp_path, end_with_decisions):
    rng = np.random.default_rng(5)
    calls = list(_calls(rng))
    if not end_with_decisions:
        calls = calls[:-1]  # the last call a state: nothing held at close
    target = np.array([50.0, 50.0, 10.0])
    child = bag_process.EngineBagProcess(tmp_path / "child" / "bag", 4.0, target)  # the same names: metadata
    here = EngineBag(tmp_path / "here" / "bag", 4.0, target)
    sends = []
    send = child._connection.send

    def counted(message):
        sends.append(message)
        send(message)

    child._connection.send = counted
    for (name, args, kwargs), (old_name, old_args, old_kwargs) in calls:
        getattr(child, f"write_{name}")(*args, **kwargs)
        getattr(here, f"write_{old_name}")(*old_args, **old_kwargs)
    counts = child.close()
    assert counts == here.close()
    assert counts["/attacker_1/odom"] == 10
    same_bags(tmp_path / "here" / "bag", tmp_path / "child" / "bag")
    messages = sends[:-1]  # the close word last
    assert sends[-1] is None
    assert [len(m) for m in messages] == [1] + [2] * (len(messages) - 1 - end_with_decisions) + [1] * end_with_decisions
    assert [name for m in messages for name, _ in m] == [name for (name, _, _), _ in calls]


def test_held_decisions_reach_a_child_that_failed_and_close_reports_it(tmp_path):
    bag = bag_process.EngineBagProcess(tmp_path / "bag", 4.0, np.zeros(3))
    ids = np.array([0, 1])
    bag.write_decisions(0.0, ids, np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2, int), None, np.zeros((2, 3)),
                        None, None, edges=np.array([[1, 0]]))  # not a < b
    with pytest.raises(RuntimeError, match="edges must be"):
        bag.close()
    with pytest.raises(RuntimeError, match="is closed"):
        bag.write_decisions(0.0, ids, np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2, int), None,
                            np.zeros((2, 3)), None, None, edges=np.zeros((0, 2), int))
    with pytest.raises(RuntimeError, match="is closed"):
        bag.write_state(0.0, ids, {key: np.zeros((2, 3)) for key in bag_process.STATE_COLUMNS}, None)


@pytest.mark.skipif(not hasattr(__import__("fcntl"), "F_GETPIPE_SZ"), reason="Linux pipes only")
def test_the_calls_pipe_holds_a_mebibyte(tmp_path):
    import fcntl

    bag = bag_process.EngineBagProcess(tmp_path / "bag", 4.0, np.zeros(3))
    try:
        assert fcntl.fcntl(bag._connection.fileno(), fcntl.F_GETPIPE_SZ) == bag_process.PIPE_BYTES
    finally:
        bag.close()


@pytest.mark.parametrize("fleet", [27, bag_process.NICE_MAX_FLEET - 1, bag_process.NICE_MAX_FLEET, 1000])
def test_a_small_fleets_child_runs_niced(tmp_path, fleet):
    import os
    import time

    mine = os.getpriority(os.PRIO_PROCESS, 0)
    niced = fleet < bag_process.NICE_MAX_FLEET
    assert bag_process.child_niceness(fleet) == (bag_process.CHILD_NICENESS if niced else 0)
    expected = min(mine + bag_process.CHILD_NICENESS, 19) if niced else mine
    bag = bag_process.open_engine_bag(tmp_path / "bag", 4.0, np.zeros(3), process=True, fleet=fleet)
    try:
        assert isinstance(bag, bag_process.EngineBagProcess)
        deadline = time.monotonic() + 30  # the child sets it first thing, but asynchronously
        while os.getpriority(os.PRIO_PROCESS, bag.pid) != expected and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # and it stays so
        assert os.getpriority(os.PRIO_PROCESS, bag.pid) == expected
        assert os.getpriority(os.PRIO_PROCESS, 0) == mine
    finally:
        bag.close()
