"""Stop signals wait for the executor's spin to return (``fishuav_msgs_py.interrupt``), then act as before."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from fishuav_msgs_py.interrupt import DeferredSignals


class SignalDuringCallback:
    """A stand-in executor whose "callback" receives a signal and goes on running Python code."""

    def __init__(self, signum: int) -> None:
        self.signum, self.completed = signum, 0

    def spin_once(self, timeout_sec: float) -> None:
        os.kill(os.getpid(), self.signum)
        total = sum(range(10_000))  # Python runs on: a raising handler would interrupt it here
        self.completed += total > 0


def test_sigint_during_a_spin_is_raised_after_the_callback_completed():
    executor = SignalDuringCallback(signal.SIGINT)
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), DeferredSignals() as signals:
        signals.spin_once(executor, timeout_sec=0.1)
    assert executor.completed == 1
    assert signal.getsignal(signal.SIGINT) is before  # the handler in place is back


def test_the_handler_in_place_is_called_once_per_signal_kind_after_the_spin():
    received: list[int] = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    try:
        executor = SignalDuringCallback(signal.SIGTERM)
        with DeferredSignals() as signals:
            signals.spin_once(executor, timeout_sec=0.1)
            assert received == [signal.SIGTERM] and executor.completed == 1
            os.kill(os.getpid(), signal.SIGTERM)  # outside a spin: at once
            assert received == [signal.SIGTERM] * 2
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_an_ignored_signal_stays_ignored_and_a_default_one_still_ends_the_process():
    script = textwrap.dedent("""
        import os, signal, sys
        from fishuav_msgs_py.interrupt import DeferredSignals
        class Executor:
            def spin_once(self, timeout_sec):
                os.kill(os.getpid(), signal.SIGINT)
                os.kill(os.getpid(), signal.SIGTERM)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        with DeferredSignals() as signals:
            signals.spin_once(Executor(), 0.1)
        print("not reached", flush=True)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == -signal.SIGTERM and "not reached" not in result.stdout


def test_sigint_inside_a_held_block_is_raised_at_its_end_not_inside_it():
    completed = []
    with pytest.raises(KeyboardInterrupt), DeferredSignals() as signals:
        for step in range(3):
            with signals.holding():
                if step == 1:
                    os.kill(os.getpid(), signal.SIGINT)
                completed.append(sum(range(10_000)) > 0)  # Python runs on inside the block
    assert completed == [True, True]  # step 1 finished, step 2 never began


def test_a_signal_held_over_a_block_that_raised_acts_once_the_raise_is_handled():
    with pytest.raises(KeyboardInterrupt), DeferredSignals() as signals:
        try:
            with signals.holding():
                os.kill(os.getpid(), signal.SIGINT)
                raise ValueError("the block's own failure")
        except ValueError:
            pass  # handled: the context's end delivers the held Ctrl-C
