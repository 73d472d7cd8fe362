"""The terminal progress: a bar redrawn in place on a terminal, plain lines when piped."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys

from fishuav_swarm.viz.progress import Progress


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_bar_is_redrawn_in_place_with_time_rtf_alive_and_caught():
    stream = FakeTerminal()
    progress = Progress(100.0, stream=stream)
    progress._last_draw = -1.0
    progress.update(50.0, {"1": 3, "4": 1}, captured=2, alive=25)
    progress.update(100.0, {"1": 4}, captured=3, alive=24)  # the last step always draws
    progress.close()
    text = stream.getvalue()
    frames = text.split("\r")[1:]
    assert len(frames) == 2 and text.endswith("\n")
    assert re.match(r"\[#{15} {15}\]\s+50\.0/100 s\s+[\d.]+x\s+zones 1:3 4:1\s+alive 25 caught 2", frames[0])
    assert frames[1].startswith("[" + "#" * 30 + "]") and "alive 24 caught 3" in frames[1]
    assert "\n" not in "".join(frames)[:-1]  # one line, redrawn


def test_the_bar_redraws_at_most_ten_times_a_second():
    stream = FakeTerminal()
    progress = Progress(100.0, stream=stream)
    for step in range(1, 200):
        progress.update(step * 0.2, {}, captured=0, alive=27)
    assert stream.getvalue().count("\r") <= 3  # the loop takes far less than 0.3 s


def test_piped_output_is_plain_lines_every_ten_simulated_seconds():
    stream = io.StringIO()
    progress = Progress(30.0, stream=stream)
    for step in range(0, 151):
        progress.update(step * 0.2, {"2": 1}, captured=0, alive=9)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert [line.split()[0] for line in lines] == ["t=", "t=", "t=", "t="]
    assert [float(line.split()[1]) for line in lines] == [0.0, 10.0, 20.0, 30.0]
    assert all("\r" not in line and "alive=9 caught=0" in line for line in lines)


def test_a_real_run_draws_the_bar_on_a_terminal(tmp_path):
    """The command, its stderr a pseudo-terminal: bar frames, not lines."""
    primary, secondary = os.openpty()
    try:
        proc = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--n", "6",
                               "--vehicle", "kinematic", "--duration", "6", "--no-plot", "--no-record",
                               "--out", str(tmp_path / "run")], stderr=secondary, stdout=subprocess.PIPE,
                              timeout=180)
        os.close(secondary)
        chunks = []
        while True:
            try:
                chunk = os.read(primary, 65536)
            except OSError:
                break
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(primary)
    assert proc.returncode == 0
    terminal = b"".join(chunks).decode(errors="replace")
    assert "\r[" in terminal and "6.0/6 s" in terminal and "alive 6" in terminal
    assert "t=" not in terminal  # not the piped form
