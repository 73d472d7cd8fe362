"""trajectories.csv and metrics.csv parsed while a run writes them, for the figure process.

Parsing the CSVs is most of what loading a run costs (N = 1000, 60 s: 300 000 trajectory rows, ~1.7 s of CPU).
The figure process (:mod:`fishuav_swarm.viz.figure_process`) waits while the run flies; :class:`RunTail` lets
it parse the rows as the run writer appends them (complete lines only, with the very function
:func:`~fishuav_swarm.viz.plot.load_run` uses, line by line), so that after the run only the last block is left.
:meth:`RunTail.tables` returns what ``load_run`` would read from the finished files (``test_output_processes.py``
compares every array), or None when anything is off (a file replaced or shortened under it, a row that does
not parse): the caller then reads the files as ``load_run`` always does, which also gives its exact errors.

Files of an earlier run in the same directory are never read: reading starts once ``config.yaml`` is newer
than the tail (the run writer creates both CSVs, truncated, before it writes ``config.yaml``).
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np

from fishuav_swarm.viz.plot import TRAJECTORY_COLUMNS, CsvTables, parse_csv_rows


class _CsvTail:
    """One CSV file read from where the last read stopped; its rows parsed one block of complete lines at a time."""

    def __init__(self, path: Path, numeric: tuple[str, ...] | None, text: tuple[str, ...] = (),
                 blank: dict[str, float] | None = None) -> None:
        self.path, self.numeric, self.text, self.blank = path, numeric, text, blank
        self.offset = 0
        self.identity: tuple[int, int] | None = None  # (device, inode) of the file being read
        self.partial = b""  # bytes after the last line end
        self.header: list[str] | None = None
        self.blocks: list[dict[str, np.ndarray]] = []

    def read(self) -> None:
        """Parse the complete lines appended since the last read. Raises OSError / ValueError when the file
        is not what was read before (replaced, shortened) or a row does not parse."""
        with open(self.path, "rb") as f:
            stat = os.fstat(f.fileno())
            identity = (stat.st_dev, stat.st_ino)
            if self.identity is not None and (identity != self.identity or stat.st_size < self.offset):
                raise ValueError(f"{self.path} was replaced or shortened while it was read")
            self.identity = identity
            f.seek(self.offset)
            data = f.read()
        self.offset += len(data)
        data = self.partial + data
        end = data.rfind(b"\n") + 1
        self.partial = data[end:]
        self._parse(data[:end])

    def finish(self) -> tuple[list[str], dict[str, np.ndarray]]:
        """The rest of the file (its last line even without a line end), then the header and every column."""
        self.read()
        rest, self.partial = self.partial, b""
        if rest:
            self._parse(rest)
        if self.header is None:
            raise ValueError(f"{self.path} has no header line")
        if not self.blocks:
            return self.header, parse_csv_rows(self.header, [], self._numeric(), self.text, self.blank)
        return self.header, {name: np.concatenate([block[name] for block in self.blocks]) for name in self.blocks[0]}

    def _numeric(self) -> tuple[str, ...]:
        return tuple(self.header) if self.numeric is None else self.numeric

    def _parse(self, data: bytes) -> None:
        if not data:
            return
        text = data.decode().replace("\r\n", "\n").replace("\r", "\n")  # as read_text's universal newlines
        lines = text.split("\n")
        if text.endswith("\n"):
            lines.pop()  # the empty string after the last line end
        if self.header is None:
            first = lines.pop(0)
            self.header = first.split(",") if first else []
            if self.numeric is None:  # metrics.csv: load_run takes the names from the csv module
                self.header = next(csv.reader([first]), [])
        if lines:
            self.blocks.append(parse_csv_rows(self.header, lines, self._numeric(), self.text, self.blank))


class RunTail:
    """Both CSVs of ``run_dir`` parsed as they grow (see the module docstring)."""

    def __init__(self, run_dir: str | Path, since_ns: int | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.since_ns = time.time_ns() if since_ns is None else int(since_ns)
        self._trajectories = _CsvTail(self.run_dir / "trajectories.csv", TRAJECTORY_COLUMNS["numeric"],
                                      TRAJECTORY_COLUMNS["text"], TRAJECTORY_COLUMNS["blank"])
        self._metrics = _CsvTail(self.run_dir / "metrics.csv", None)
        self._started = False
        self.failed: str | None = None  # why the tail gave up (the caller reads the files instead)

    def poll(self) -> None:
        """Parse what the run has appended since the last poll (nothing before this run's ``config.yaml``)."""
        if self.failed is not None or not self._begun():
            return
        try:
            self._trajectories.read()
            self._metrics.read()
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            self.failed = f"{type(exc).__name__}: {exc}"

    def tables(self) -> CsvTables | None:
        """trajectories.csv and metrics.csv as :func:`~fishuav_swarm.viz.plot.load_run` reads them, once the
        run is over; None if the tail gave up or never saw this run's files."""
        if self.failed is not None or not self._begun():
            return None
        try:
            return {"trajectories.csv": self._trajectories.finish(), "metrics.csv": self._metrics.finish()}
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            return None

    def _begun(self) -> bool:
        if not self._started:
            try:
                self._started = (self.run_dir / "config.yaml").stat().st_mtime_ns >= self.since_ns
            except OSError:
                return False
        return self._started
