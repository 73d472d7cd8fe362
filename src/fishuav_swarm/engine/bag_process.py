"""The reference engine's bag written by a forked child process: the same :class:`EngineBag`, on another core.

Encoding a step's odometry, commands and scene and writing them to MCAP costs about as much as the engine's
step at N = 27 (issue 16). :class:`EngineBagProcess` has the writing calls of :class:`EngineBag`
(:meth:`write_state`, :meth:`write_vehicles`, :meth:`write_decisions`) and hands their arguments (arrays,
pickled) through a pipe to a child process that runs an :class:`EngineBag` with them, in the same order: the bag
is byte for byte the one the engine's own process writes (``test_output_processes.py`` and
``test_bag_process.py`` compare the files).

What travels is kept small, as the engine's process is the run's critical path: :meth:`write_vehicles` sends
the alive vehicles' raw state rows (``vehicles.world_rows(ids)``: plant rows or positions and velocities) and
the child computes their ``world()`` with body rates; the graph goes as its edge list (``write_decisions(...,
edges=...)``, the pairs the engine already found) or else as the bit-packed adjacency; and the decisions of a
step are held back and sent with the next state, one pipe message a step. The calls' pipe holds 1 MiB (Linux),
so a busy machine that takes the child off the CPU for a moment does not stop the engine in ``write``, and a
small fleet's child runs at niceness :data:`CHILD_NICENESS` (:func:`child_niceness`), so that waking it does not
take the engine's core.

The child is forked (no re-import; it imports rclpy's serialisation and the MCAP writer itself, while the
engine starts), so it is started only when forking is safe: on a platform with ``fork``, from
a process that runs no other Python thread and is not a daemonic worker (a Dask or ``multiprocessing.Pool``
worker); otherwise, or with ``FISHUAV_BAG_PROCESS=0``, :func:`open_engine_bag` returns the in-process
:class:`EngineBag`. The child ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole process group; the parent
then closes the bag), writes everything it was sent, and closes the bag when the parent says so or is gone
(end of file on the pipe), so an interrupted run keeps its bag. A failure in the child is reported when the
parent closes the bag (``RuntimeError`` with the child's error), after the CSVs are already written.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from fishuav_dynamics.core.vehicle import WorldRows
from fishuav_swarm.outputs import fork_is_safe

ENCODERS = ("cdr", "rclpy")  # EngineBag's encoders
MAX_PENDING = 20_000  # messages (~15 MB of odometry) queued for the writer before a step waits
BAG_PROCESS_ENV = "FISHUAV_BAG_PROCESS"  # "0": write the bag in the engine's process (in its writer thread)
# The child's scheduling niceness for fleets below NICE_MAX_FLEET. On a busy machine the child woken by each
# step's message would take the engine's core (the engine's time in ``write``, evade N = 27, load ~3, 3 runs:
# 175-895 ms at 0, 10-61 ms at 5); there the engine is the run's critical path and the child has the slack.
# A large fleet's child is the slow side (forage N = 1000, default outputs, quiet machine, 3 alternating rounds:
# loop 6.13-6.87 s at 0 against 7.02-7.23 s at 5), so it keeps the default priority.
CHILD_NICENESS = 5
NICE_MAX_FLEET = 256  # UAVs


def child_niceness(fleet: int) -> int:
    """The bag child's niceness increment for a run of ``fleet`` UAVs (0: as its parent)."""
    return CHILD_NICENESS if fleet < NICE_MAX_FLEET else 0
PIPE_BYTES = 1 << 20  # the calls' pipe buffer (Linux's default maximum, /proc/sys/fs/pipe-max-size)
EDGES_INT32_MAX = 2**31 - 1  # fleets up to this size send their edges as int32 (half the bytes)
STATE_COLUMNS = ("position", "velocity", "euler", "body_rates")  # what EngineBag.write_state encodes
_CLOSE = None  # the parent's last message


def check_options(*, marker_every: int = 1, encoder: str = "cdr", max_pending: int = MAX_PENDING,
                  batch: bool = True) -> None:
    """Raise ``ValueError`` naming the first invalid :class:`~fishuav_swarm.engine.bag.EngineBag` option."""
    if isinstance(marker_every, bool) or not isinstance(marker_every, int | np.integer) or marker_every < 1:
        raise ValueError(f"marker_every must be an integer >= 1, got {marker_every!r}")
    if encoder not in ENCODERS:
        raise ValueError(f"encoder must be one of {ENCODERS}, got {encoder!r}")
    if max_pending < 1:
        raise ValueError(f"max_pending must be >= 1, got {max_pending!r}")


def open_engine_bag(bag_dir: str | Path, attacker_radius: float, target: np.ndarray, obstacles=None, *,
                    process: bool | None = None, fleet: int = 0, **options: Any) -> Any:
    """The run's bag writer: :class:`EngineBagProcess` where a child process can be forked (``process`` None:
    unless ``FISHUAV_BAG_PROCESS=0``), else :class:`EngineBag`. ``fleet``: the run's UAVs (the child's
    niceness, :func:`child_niceness`). ``options`` are EngineBag's."""
    if process is None:
        process = os.environ.get(BAG_PROCESS_ENV, "1") != "0" and fork_is_safe()
    if process:
        return EngineBagProcess(bag_dir, attacker_radius, target, obstacles, niceness=child_niceness(fleet),
                                **options)
    from fishuav_swarm.engine.bag import EngineBag  # noqa: PLC0415 (rclpy, mcap: only where the bag is written)

    return EngineBag(bag_dir, attacker_radius, target, obstacles, **options)


class EngineBagProcess:
    """:class:`EngineBag`'s writing calls, carried out by a forked child (see the module docstring)."""

    def __init__(self, bag_dir: str | Path, attacker_radius: float, target: np.ndarray, obstacles=None, *,
                 niceness: int = CHILD_NICENESS, **options: Any) -> None:
        check_options(**options)  # a bad option fails here, before anything is forked
        self.path = Path(bag_dir)
        context = multiprocessing.get_context("fork")
        calls_in, self._connection = context.Pipe(duplex=False)  # the calls: parent -> child
        self._results, results_out = context.Pipe(duplex=False)  # the counts or the error: child -> parent
        _widen(self._connection)
        self._process = context.Process(
            target=_bag_worker, name=f"EngineBag[{self.path.name}]", daemon=True,
            args=(calls_in, results_out, (self._connection, self._results), str(bag_dir), float(attacker_radius),
                  np.asarray(target, dtype=float), obstacles, options, int(niceness)))
        self._process.start()
        calls_in.close()
        results_out.close()
        self._closed = False
        self._held: list[tuple[str, tuple]] = []  # write_decisions' calls, sent with the next one
        self._counts: dict[str, int] | None = None

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def write_state(self, t: float, ids: np.ndarray, state: dict[str, np.ndarray],
                    attacker: tuple[np.ndarray, np.ndarray] | None) -> None:
        """:meth:`EngineBag.write_state` in the child (only the columns it encodes are sent)."""
        n = len(ids)
        columns = {key: np.asarray(state[key])[:n] for key in STATE_COLUMNS}
        self._send(("state", (float(t), np.asarray(ids), columns, attacker)))

    def write_vehicles(self, t: float, ids: np.ndarray, vehicles: WorldRows,
                       attacker: tuple[np.ndarray, np.ndarray] | None) -> None:
        """:meth:`EngineBag.write_vehicles` in the child: the raw rows travel, the child computes ``world()``."""
        self._send(("vehicles", (float(t), np.asarray(ids), vehicles, attacker)))

    def write_decisions(self, t: float, ids: np.ndarray, commands: np.ndarray, positions: np.ndarray,
                        zone: np.ndarray, adjacency: np.ndarray | None, w_food: np.ndarray,
                        w_attacker: np.ndarray | None, attacker_position: np.ndarray | None,
                        wind: np.ndarray | None = None, target: np.ndarray | None = None,
                        edges: np.ndarray | None = None) -> None:
        """:meth:`EngineBag.write_decisions` in the child: ``edges`` (int32 on the way) if given, else the
        adjacency bit-packed. Held back and sent with the next call (one pipe message a step)."""
        if self._closed:
            raise RuntimeError(f"bag {self.path} is closed")
        if edges is not None:
            edges = np.asarray(edges)
            graph = ("edges", edges.astype(np.int32) if len(ids) <= EDGES_INT32_MAX else edges)
        else:
            adjacency = np.asarray(adjacency, dtype=bool)
            graph = ("adjacency", (np.packbits(adjacency), adjacency.shape))
        self._held.append(("decisions", (float(t), np.asarray(ids), commands, positions, zone, graph, w_food,
                                         w_attacker, attacker_position, wind, target)))

    def _send(self, call: tuple[str, tuple] | None) -> None:
        """Send the held calls and ``call`` as one pipe message (``call`` None: only the held ones)."""
        if self._closed:
            raise RuntimeError(f"bag {self.path} is closed")
        calls, self._held = self._held, []
        if call is not None:
            calls.append(call)
        if not calls:
            return
        try:
            self._connection.send(calls)
        except (BrokenPipeError, ConnectionResetError, EOFError) as exc:
            self._closed = True
            raise RuntimeError(f"the bag writer process of {self.path} is gone "
                               f"(exit code {self._process.exitcode})") from exc

    def close(self) -> dict[str, int]:
        """Wait until the child has written and closed the bag; its message counts per topic. Idempotent.
        Raises ``RuntimeError`` with the child's error if it failed."""
        if self._counts is not None:
            return dict(self._counts)
        result: dict[str, Any] | None = None
        try:
            try:
                if not self._closed:
                    self._send(None)  # what write_decisions held back
            except RuntimeError:
                pass  # the child is gone: close() reports it below
            self._closed = True
            try:
                self._connection.send(_CLOSE)
            except (BrokenPipeError, ConnectionResetError):
                pass  # already gone: its result (if any) is still in the pipe
            while result is None and (self._process.is_alive() or self._results.poll()):
                if self._results.poll(0.5):
                    try:
                        result = self._results.recv()
                    except EOFError:
                        break
        finally:
            self._process.join()
            self._connection.close()
            self._results.close()
        if result is None or result.get("error"):
            detail = result["error"] if result else f"exit code {self._process.exitcode}, no result"
            raise RuntimeError(f"the bag writer process of {self.path} failed: {detail}")
        self._counts = result["counts"]
        return dict(self._counts)


def _bag_worker(connection, results, parent_ends, bag_dir: str, attacker_radius: float, target: np.ndarray,
                obstacles, options: dict[str, Any], niceness: int = CHILD_NICENESS) -> None:
    """The child: an EngineBag fed with every call received, closed at the parent's word or end of file."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C / SIGTERM of the group: the parent closes us
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if niceness:
        with contextlib.suppress(OSError):
            os.nice(niceness)
    for end in parent_ends:  # the parent's ends: else the calls never reach end of file when the parent dies
        end.close()
    error = None
    bag = None
    counts: dict[str, int] = {}
    try:
        from fishuav_swarm.engine.bag import EngineBag  # noqa: PLC0415 (imported here, while the parent flies)

        bag = EngineBag(bag_dir, attacker_radius, target, obstacles, **options)
        while True:
            try:
                call = connection.recv()
            except EOFError:
                break  # the parent is gone: close what we have
            if call is _CLOSE:
                break
            for name, args in call:
                _carry_out(bag, name, args)
    except BaseException as exc:  # noqa: BLE001 (reported to the parent at close)
        error = f"{type(exc).__name__}: {exc}"
        traceback.print_exc(file=sys.stderr)
        _drain(connection)
    finally:
        if bag is not None:
            try:
                counts = bag.close()
            except BaseException as exc:  # noqa: BLE001
                error = error or f"closing the bag: {type(exc).__name__}: {exc}"
    try:
        results.send({"counts": counts, "error": error})
    except (BrokenPipeError, ConnectionResetError, OSError):
        pass  # the parent is gone
    connection.close()
    results.close()


def _widen(connection) -> None:
    """Give the calls' pipe :data:`PIPE_BYTES` of buffer where the platform lets us (Linux ``F_SETPIPE_SZ``),
    so the engine runs on while the child is off the CPU for a moment, instead of waiting in ``write``."""
    try:
        import fcntl  # noqa: PLC0415 (POSIX only)

        fcntl.fcntl(connection.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (ImportError, AttributeError, OSError):
        pass  # the default buffer (64 KiB): slower on a busy machine, the same bag


def _carry_out(bag, name: str, args: tuple) -> None:
    """One call of the parent's on the child's :class:`EngineBag`."""
    if name == "state":
        bag.write_state(*args)
    elif name == "vehicles":
        bag.write_vehicles(*args)
    else:
        t, ids, commands, positions, zone, (graph, data), *rest = args
        if graph == "edges":
            bag.write_decisions(t, ids, commands, positions, zone, None, *rest, edges=data)
        else:
            packed, shape = data
            adjacency = np.unpackbits(packed, count=int(np.prod(shape))).reshape(shape).astype(bool)
            bag.write_decisions(t, ids, commands, positions, zone, adjacency, *rest)


def _drain(connection) -> None:
    """After a failure, read (and drop) the parent's calls until it closes, so it never blocks on a full pipe."""
    while True:
        try:
            if connection.recv() is _CLOSE:
                return
        except (EOFError, OSError):
            return
