"""Ctrl-C and SIGTERM between spins, never inside a ROS callback.

A stop signal whose handler raises (``KeyboardInterrupt``) while rclpy's EventsExecutor is calling into Python
does not arrive as that exception: pybind11 turns it into ``RuntimeError: Unable to convert call argument '0'
to Python object`` in the spinning thread, or the executor logs it as a FATAL callback exception (seen in CI: an
interrupted runner exited with 1 instead of 130). Inside ``with DeferredSignals() as signals:``,
``signals.spin_once(executor, t)`` holds SIGINT and SIGTERM while the executor runs and hands them to the handlers
that were in place as soon as it returns; outside a spin they act at once. ``with signals.holding():`` does the
same for any block: the reference engine holds them over each step, because a ``KeyboardInterrupt`` raised
inside a numba kernel's call into Python comes out as ``SystemError`` (seen in CI: a Ctrl-C'd reference run
exited 1 instead of 130). Every program keeps its own meaning of a signal, delivered at a safe point.

:func:`call_within` bounds a DDS call that may never return (Fast DDS blocked on a killed peer's shared memory):
the caller goes on after the timeout and the call is left to a daemon thread.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class DeferredSignals:
    """A context manager: stop signals that land during :meth:`spin_once` or :meth:`holding` wait for its end."""

    def __init__(self) -> None:
        self._previous: dict[int, object] = {}
        self._held: list[int] = []
        self._spinning = False

    def __enter__(self) -> DeferredSignals:
        if threading.current_thread() is threading.main_thread():  # elsewhere Python delivers no signals
            for num in STOP_SIGNALS:
                # a handler set outside Python (getsignal() is None) could not be put back: leave it alone
                if signal.getsignal(num) is not None:
                    self._previous[num] = signal.signal(num, self._on_signal)
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is None:  # a signal held over a block that raised, and the raise was handled: act now
            self._deliver_held()
        for num, handler in self._previous.items():
            signal.signal(num, handler)
        self._previous = {}

    def _on_signal(self, signum: int, frame: object) -> None:
        if self._spinning:
            self._held.append(signum)
        else:
            _deliver(signum, self._previous.get(signum, signal.SIG_DFL))

    def holding(self) -> _Held:
        """``with signals.holding():`` stop signals that land inside the block wait for its end, then act as their
        handlers would. A block that raises keeps its exception; what it held acts at the next block's end, or
        when the context ends without an exception."""
        return _Held(self)

    def spin_once(self, executor, timeout_sec: float) -> None:
        """``executor.spin_once(timeout_sec=...)`` (one callback), then whatever stop signal arrived meanwhile."""
        with self.holding():
            executor.spin_once(timeout_sec=timeout_sec)

    def spin_until_complete(self, executor, future, timeout_sec: float) -> None:
        """``executor.spin_until_future_complete(future, timeout_sec)``: every callback that is ready for up to
        ``timeout_sec`` (or until ``future`` is done) in one call, then whatever stop signal arrived meanwhile."""
        with self.holding():
            executor.spin_until_future_complete(future, timeout_sec=timeout_sec)

    def _deliver_held(self) -> None:
        if self._held:
            held, self._held = dict.fromkeys(self._held), []
            for num in held:
                _deliver(num, self._previous.get(num, signal.SIG_DFL))


class _Held:
    """:meth:`DeferredSignals.holding`'s context manager (a class: cheaper per step than a generator)."""

    __slots__ = ("_signals",)

    def __init__(self, signals: DeferredSignals) -> None:
        self._signals = signals

    def __enter__(self) -> None:
        self._signals._spinning = True

    def __exit__(self, kind: object, *exc: object) -> None:
        self._signals._spinning = False
        if kind is None:
            self._signals._deliver_held()


def _deliver(signum: int, handler: object) -> None:
    """Do what ``handler`` would have done on ``signum``."""
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)


def call_within(call: Callable[[], object], timeout_s: float, name: str) -> bool:
    """Run ``call()`` in a daemon thread called ``name`` and wait at most ``timeout_s`` for it: True if it returned
    (an exception it raised is raised here), False if it is still running (left to its thread)."""
    failure: list[BaseException] = []

    def run() -> None:
        try:
            call()
        except BaseException as exc:  # noqa: BLE001 (raised in the caller's thread)
            failure.append(exc)

    thread = threading.Thread(target=run, name=name, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        return False
    if failure:
        raise failure[0]
    return True
