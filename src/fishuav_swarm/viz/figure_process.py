"""Figures drawn by a process forked when the run starts, which imports matplotlib while the run flies.

Importing matplotlib and the plotting module costs about a second of CPU, paid after the flight when the run
command plots in its own process. :class:`FigureProcess` forks a child before the flight (before numba or ROS is
imported, so the child is small); the child imports :mod:`fishuav_swarm.viz.plot` at once, then waits. After the
run, :meth:`FigureProcess.plot` sends it the run directory; it runs :func:`~fishuav_swarm.viz.plot.plot_run`
(its messages go to the same stdout/stderr) and answers with the paths written. The figures are the ones the run
command's own process draws: the same function, the same files.

It is used only where forking is safe (``fork`` exists, no other Python thread runs, not a daemonic worker).
While it waits it parses the run's CSVs as they are written (:class:`~fishuav_swarm.viz.run_tail.RunTail`), so
that loading the run costs only its last block afterwards. If the child is gone without an answer (killed),
:meth:`plot` returns None and the caller plots in its own process; a figure that fails in the child raises
:class:`FigureError` with the child's message. The child ignores SIGINT (Ctrl-C reaches the whole process
group): an interrupted run still gets its figures, and a Ctrl-C while the figures are drawn stops the child
(SIGTERM) and the command.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable
from multiprocessing.connection import Connection, Pipe
from pathlib import Path

TAIL_INTERVAL_S = 0.25  # how often the waiting child parses what the run has appended to its CSVs


class FigureError(RuntimeError):
    """``plot_run`` failed in the figure process (the message is the child's)."""


class FigureProcess:
    """A forked child with matplotlib imported, waiting to plot one run directory (see the module docstring)."""

    def __init__(self, log: Callable[[str], None], run_dir: str | Path | None = None) -> None:
        for stream in (sys.stdout, sys.stderr):  # else the child inherits (and may print) our unflushed text
            stream.flush()
        since_ns = time.time_ns()  # files of run_dir older than this are an earlier run's
        parent_end, child_end = Pipe(duplex=True)
        pid = os.fork()
        if pid == 0:  # pragma: no cover (the child; the tests see it through its answers)
            parent_end.close()
            _serve(child_end, log, None if run_dir is None else Path(run_dir), since_ns)
        child_end.close()
        self.pid = pid
        self._connection: Connection | None = parent_end
        self.tailed: bool | None = None  # after plot: whether the CSVs came from the tail (else from the files)

    def plot(self, run_dir: str | Path, animation: str) -> list[Path] | None:
        """``plot_run(run_dir, animation=animation)`` in the child: the written paths, or None if the child is
        gone without an answer. Raises :class:`FigureError` if plotting failed there."""
        connection = self._take()
        if connection is None:
            return None
        try:
            try:
                connection.send((str(run_dir), animation))
                status, payload = connection.recv()
            except (EOFError, OSError):
                return None
            except KeyboardInterrupt:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGTERM)
                raise
        finally:
            connection.close()
            self._reap()
        if status != "ok":
            raise FigureError(payload)
        paths, self.tailed = payload
        return [Path(p) for p in paths]

    def cancel(self) -> None:
        """No figures after all (an error, ``--no-plot`` decided late): the child exits. Idempotent."""
        connection = self._take()
        if connection is None:
            return
        with contextlib.suppress(OSError):
            connection.send(None)
        connection.close()
        self._reap()

    def _take(self) -> Connection | None:
        connection, self._connection = self._connection, None
        return connection

    def _reap(self) -> None:
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self.pid, 0)


def _serve(connection: Connection, log: Callable[[str], None], run_dir: Path | None, since_ns: int) -> None:
    """The child: import the plotting module, parse ``run_dir``'s CSVs as they grow while it waits for a run
    directory (or None), plot it, answer, exit."""
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        tail = None
        try:
            from fishuav_swarm.viz.plot import plot_run  # noqa: PLC0415 (the import this process is for)
            from fishuav_swarm.viz.run_tail import RunTail  # noqa: PLC0415

            tail = None if run_dir is None else RunTail(run_dir, since_ns)
        except BaseException as exc:  # noqa: BLE001 (answered when asked)
            plot_run, import_error = None, f"{type(exc).__name__}: {exc}"
        try:
            while tail is not None and not connection.poll(TAIL_INTERVAL_S):
                tail.poll()
            request = connection.recv()
        except (EOFError, OSError):
            request = None
        if request is not None:
            asked, animation = request
            if plot_run is None:
                answer = ("error", import_error)
            else:
                tables = tail.tables() if tail is not None and Path(asked) == run_dir else None
                try:
                    answer = ("ok", ([str(p) for p in plot_run(asked, animation=animation, log=log, tables=tables)],
                                     tables is not None))
                except Exception as exc:  # noqa: BLE001 (the parent prints it as the in-process path does)
                    answer = ("error", str(exc))
            with contextlib.suppress(OSError):
                connection.send(answer)
    except BaseException:  # noqa: BLE001 (never run the parent's code after a fork)
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
