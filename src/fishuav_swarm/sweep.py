"""``python -m fishuav_swarm.sweep``: seeded Monte-Carlo studies over a parameter grid on Dask, resumable.

    python -m fishuav_swarm.sweep --scenario evade --seeds 0:40 \\
        --set attacker.speed_ratio=0.6,0.8,1.0,1.2,1.4 --set swarm.n=27,64 \\
        --engine reference --vehicle dynamic --out sweeps/attacker-speed [--workers N] [--scheduler tcp://HOST:8786]
    python -m fishuav_swarm.sweep --plan study.yaml      # the same study from a file (DIR/sweep.yaml is one)
    python -m fishuav_swarm.sweep report DIR             # table.md and figures/ again from DIR/runs.csv

The grid is the product of the ``--set`` value lists; every (cell, seed) is one run: its configuration is
resolved and validated like ``fishuav_swarm.run``'s (defaults → scenario → ``--config`` → the cell's values, the
seed as ``mission.seed``) before anything runs, and each task flies it through :func:`fishuav_swarm.run.fly`,
the call ``python -m fishuav_swarm.run`` makes, so a run's summary equals that of a single run with the same
seed and configuration (bar the wall time).

Tasks run on Dask distributed: an embedded ``LocalCluster`` (one worker process per core, one thread each) or an
existing cluster (``--scheduler``). A run's key is a hash of its resolved configuration, engine, vehicle and
duration. ``DIR/runs.jsonl`` is the run log: one JSON line per finished run (its summary, or its error),
appended and flushed by this process as each result arrives; a re-run of the same command skips every key in
it, so a sweep stopped by Ctrl-C, a dead worker or a lost machine continues where it stopped, and a grown plan
(more seeds, more values) runs only what is new. A failing run is recorded with its error and the sweep goes on
(``--retry-failed`` runs the recorded failures again).

Outputs in ``DIR``: ``runs.jsonl`` (the log), ``runs.csv`` (one row per run of the plan: the swept values, seed,
key, status, error, wall time, every summary key flattened), ``sweep.yaml`` (the resolved plan: ``--plan`` reruns
it), ``table.md`` (per cell: mean ± 95 % Student-t interval of reach time, survivors, captures, minimum separation
and the diffusion / non-cooperative MSD ratios; the success rate with a Wilson interval) and ``figures/``.

Exit codes: 0 every run recorded (failures included: see ``runs.csv``), 1 runs left unrecorded (the cluster was
lost: re-run to continue), 2 invalid flags or plan (nothing run, nothing written), 130 interrupted (re-run to
continue).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import yaml

from fishuav_dynamics import ConfigError
from fishuav_swarm import run
from fishuav_swarm.config import RunConfig, check_vehicle_kind, load_config, scenario_names

ENGINES = run.ENGINES
VEHICLES = ("dynamic", "kinematic")
DEFAULT_DOMAIN_IDS = "1:102"  # ROS_DOMAIN_ID pool of the ros engine (each concurrent run on a host takes one)
LOG_NAME, CSV_NAME, PLAN_NAME, TABLE_NAME, FIGURES_NAME, RUNS_NAME = (
    "runs.jsonl", "runs.csv", "sweep.yaml", "table.md", "figures", "runs")
RESERVED_KEYS = {"mission.seed": "--seeds", "mission.scenario": "--scenario"}
Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile (Wilson interval)
FIXED_COLUMNS = ("seed", "key", "status", "error", "wall_s", "worker")
PLAN_KEYS = ("scenario", "config", "engine", "vehicle", "duration", "layout", "seeds", "set", "out", "keep_runs",
             "domain_ids")


class PlanError(ValueError):
    """A bad flag or plan entry (the CLI exits 2); the message names it."""


# --- parsing -----------------------------------------------------------------------------------------------------

def parse_seeds(spec: str | int | list) -> list[int]:
    """``0:40`` (40 seeds, 0 to 39), ``0:40:2``, ``1,5,9``, mixtures (``0:10,20``) or a list -> sorted seeds."""
    if isinstance(spec, bool):
        raise PlanError(f"--seeds: not a seed list: {spec!r}")
    if isinstance(spec, int):
        parts: list = [spec]
    elif isinstance(spec, list | tuple):
        parts = list(spec)
    else:
        parts = [p.strip() for p in str(spec).split(",")]
    seeds: list[int] = []
    for part in parts:
        try:
            if isinstance(part, str) and ":" in part:
                bounds = [int(b) for b in part.split(":")]
                if len(bounds) not in (2, 3) or (len(bounds) == 3 and bounds[2] <= 0):
                    raise ValueError
                seeds.extend(range(*bounds))
            elif isinstance(part, bool):
                raise ValueError
            else:
                seeds.append(int(part))
        except (TypeError, ValueError):
            raise PlanError(f"--seeds: {part!r} is not a seed, START:STOP or START:STOP:STEP") from None
    if not seeds:
        raise PlanError(f"--seeds: {spec!r} gives no seed")
    if min(seeds) < 0:
        raise PlanError(f"--seeds: seeds must be >= 0, got {min(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise PlanError("--seeds: a seed is listed twice")
    return sorted(seeds)


def format_seeds(seeds: list[int]) -> str | list[int]:
    """``START:STOP`` for a contiguous range, else the list (what ``sweep.yaml`` shows)."""
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}:{seeds[-1] + 1}"
    return list(seeds)


def split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` at the commas outside brackets and quotes (``[1,0,0],[0,1,0]`` is two values)."""
    values, depth, quote, current = [], 0, "", []
    for char in text:
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            values.append("".join(current).strip())
            current = []
            continue
        current.append(char)
    values.append("".join(current).strip())
    return values


def parse_scalar(text: str) -> Any:
    """A ``--set`` value as YAML (``1e-3`` too, which YAML 1.1 reads as a string)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise PlanError(f"--set: {text!r} is not a YAML value ({exc})") from None
    if isinstance(value, str):
        with contextlib.suppress(ValueError):
            return float(value)
    return value


def parse_set(item: str) -> tuple[str, list[Any]]:
    """``key=v1,v2,...`` -> (dotted key, values)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or not text.strip():
        raise PlanError(f"--set: expected KEY=V1,V2,..., got {item!r}")
    values = []
    for token in split_values(text):
        if not token:
            raise PlanError(f"--set {key}: an empty value in {text!r}")
        values.append(parse_scalar(token))
    return key, values


def nested(key: str, value: Any) -> dict[str, Any]:
    """``a.b.c`` = v -> ``{"a": {"b": {"c": v}}}`` (the override tree ``load_config`` takes)."""
    tree: Any = value
    for part in reversed(key.split(".")):
        tree = {part: tree}
    return tree


def merge(into: dict[str, Any], tree: dict[str, Any]) -> dict[str, Any]:
    for k, v in tree.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            merge(into[k], v)
        else:
            into[k] = v
    return into


# --- the plan ----------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Plan:
    """One study: what runs (scenario, grid, seeds, engine) and where its outputs go."""

    scenario: str | None = None
    config: str | None = None
    engine: str = "reference"
    vehicle: str = "dynamic"
    duration: float | None = None
    layout: str = "packed"
    seeds: list[int] = dataclasses.field(default_factory=lambda: [0])
    sets: dict[str, list[Any]] = dataclasses.field(default_factory=dict)
    out: str | None = None
    keep_runs: bool = False
    domain_ids: str = DEFAULT_DOMAIN_IDS

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "config": self.config, "engine": self.engine, "vehicle": self.vehicle,
                "duration": self.duration, "layout": self.layout, "seeds": format_seeds(self.seeds),
                "set": {k: list(v) for k, v in self.sets.items()}, "out": self.out, "keep_runs": self.keep_runs,
                "domain_ids": self.domain_ids}

    def to_yaml(self) -> str:
        head = ("# fishuav sweep plan: python -m fishuav_swarm.sweep --plan THIS_FILE reruns it (finished runs are\n"
                "# skipped); `set` is the grid (the product of the value lists), `seeds` START:STOP or a list.\n")
        return head + yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)

    @classmethod
    def from_mapping(cls, values: dict[str, Any], source: str) -> Plan:
        if not isinstance(values, dict):
            raise PlanError(f"{source}: expected a mapping of plan entries")
        unknown = sorted(set(values) - set(PLAN_KEYS))
        if unknown:
            raise PlanError(f"{source}: unknown entry {unknown[0]!r} (known: {', '.join(PLAN_KEYS)})")
        plan = cls()
        for name in ("scenario", "config", "engine", "vehicle", "duration", "layout", "out", "keep_runs",
                     "domain_ids"):
            if values.get(name) is not None:
                setattr(plan, name, values[name])
        if values.get("seeds") is not None:
            plan.seeds = parse_seeds(values["seeds"])
        sets = values.get("set") or {}
        if not isinstance(sets, dict):
            raise PlanError(f"{source}: set: expected a mapping KEY: [V1, V2, ...]")
        plan.sets = {str(k): list(v) if isinstance(v, list | tuple) else [v] for k, v in sets.items()}
        return plan

    @classmethod
    def from_file(cls, path: str | Path) -> Plan:
        try:
            values = yaml.safe_load(Path(path).read_text())
        except OSError as exc:
            raise PlanError(f"--plan: cannot read {path}: {exc.strerror}") from None
        except yaml.YAMLError as exc:
            raise PlanError(f"--plan: {path} is not valid YAML: {exc}") from None
        return cls.from_mapping(values or {}, f"--plan {path}")

    def check(self) -> None:
        """The plan's own fields (the grid's values are checked by :func:`expand`)."""
        if self.engine not in ENGINES:
            raise PlanError(f"--engine: {self.engine!r} is not one of {', '.join(ENGINES)}")
        if self.vehicle not in VEHICLES:
            raise PlanError(f"--vehicle: {self.vehicle!r} is not one of {', '.join(VEHICLES)}")
        if self.layout not in run.LAYOUTS:
            raise PlanError(f"--layout: {self.layout!r} is not one of {', '.join(run.LAYOUTS)}")
        if self.scenario is not None and self.scenario not in scenario_names():
            raise PlanError(f"--scenario: {self.scenario!r} is not one of {', '.join(scenario_names())}")
        if self.duration is not None:
            if isinstance(self.duration, bool) or not isinstance(self.duration, int | float) or not self.duration > 0:
                raise PlanError(f"--duration: must be > 0 s, got {self.duration!r}")
            self.duration = float(self.duration)
        if not self.out:
            raise PlanError("--out: the sweep directory is missing (give --out DIR or `out:` in the plan)")
        for key, values in self.sets.items():
            if key in RESERVED_KEYS:
                raise PlanError(f"--set {key}: use {RESERVED_KEYS[key]}")
            if not values:
                raise PlanError(f"--set {key}: no values")
        domain_pool(self.domain_ids)


def domain_pool(spec: str) -> range:
    """``START:STOP`` -> the ROS domain ids a host's concurrent runs take from (within 0..101)."""
    try:
        start, stop = (int(b) for b in str(spec).split(":"))
    except ValueError:
        raise PlanError(f"--domain-ids: expected START:STOP, got {spec!r}") from None
    if not 0 <= start < stop <= 102:
        raise PlanError(f"--domain-ids: need 0 <= START < STOP <= 102, got {spec!r}")
    return range(start, stop)


@dataclasses.dataclass
class RunSpec:
    """One task: a resolved configuration and how to fly it (pickled to a Dask worker)."""

    key: str
    cell: dict[str, Any]
    seed: int
    config: RunConfig
    engine: str
    vehicle: str
    duration: float | None
    layout: str
    run_dir: str | None
    domain_ids: str

    def run_argv(self) -> list[str]:
        """The ``fishuav_swarm.run`` flags of this run (the configuration itself travels resolved)."""
        argv = ["--engine", self.engine, "--vehicle", self.vehicle, "--layout", self.layout, "--quiet", "--no-plot"]
        if self.duration is not None:
            argv += ["--duration", repr(self.duration)]
        if self.run_dir is None:
            argv.append("--no-record")
        return argv


def _jsonable(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else str(value)


def run_key(config: RunConfig, engine: str, vehicle: str, duration: float, layout: str) -> str:
    """The run's identity: a hash of its resolved configuration, engine (+ layout for ros), vehicle, duration."""
    identity = {"config": config.as_dict(), "engine": engine, "vehicle": vehicle, "duration": duration,
                "layout": layout if engine == "ros" else None}
    text = json.dumps(identity, sort_keys=True, default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _resolve(plan: Plan, overrides: dict[str, Any]) -> RunConfig:
    config = load_config(plan.scenario, plan.config, overrides)
    check_vehicle_kind(config, plan.vehicle)
    return config


def _cell_text(cell: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in cell.items())


def cells(plan: Plan) -> list[dict[str, Any]]:
    """The grid: every combination of the ``--set`` values, the first key slowest."""
    keys = list(plan.sets)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*plan.sets.values())]


def expand(plan: Plan, sweep_dir: Path | None = None) -> list[RunSpec]:
    """Every run of the plan, resolved and validated (ConfigError/PlanError before anything runs)."""
    plan.check()
    try:
        _resolve(plan, {})
    except ConfigError as exc:
        raise PlanError(str(exc)) from None
    for key, values in plan.sets.items():  # one key at a time first: the error names it
        for value in values:
            try:
                _resolve(plan, nested(key, value))
            except ConfigError as exc:
                raise PlanError(f"--set {key}={value}: {exc}") from None
    specs: list[RunSpec] = []
    seen: dict[str, str] = {}
    runs_dir = (sweep_dir or Path(plan.out)).resolve() / RUNS_NAME
    for cell in cells(plan):
        for seed in plan.seeds:
            overrides: dict[str, Any] = {"mission": {"seed": seed}}
            for key, value in cell.items():
                merge(overrides, nested(key, value))
            try:
                config = _resolve(plan, overrides)
            except ConfigError as exc:
                raise PlanError(f"--set {_cell_text(cell)} (seed {seed}): {exc}") from None
            duration = run.run_duration(argparse.Namespace(duration=plan.duration), config)
            key = run_key(config, plan.engine, plan.vehicle, duration, plan.layout)
            label = f"{_cell_text(cell)} seed {seed}"
            if key in seen:
                raise PlanError(f"--set: {label} and {seen[key]} are the same run (a value listed twice?)")
            seen[key] = label
            run_dir = str(runs_dir / f"seed{seed}-{key}") if plan.keep_runs else None
            specs.append(RunSpec(key=key, cell=cell, seed=seed, config=config, engine=plan.engine,
                                 vehicle=plan.vehicle, duration=plan.duration, layout=plan.layout, run_dir=run_dir,
                                 domain_ids=plan.domain_ids))
    return specs


# --- one task (runs on a Dask worker) ----------------------------------------------------------------------------

_GRAPH_LOCK = threading.Lock()  # one ROS graph per worker process at a time (run_ros sets this process's environ)


@contextlib.contextmanager
def domain_lease(pool: range) -> Iterator[int]:
    """A ROS domain id no other run on this host holds: an exclusive lock file per id, kept for the run."""
    import fcntl  # noqa: PLC0415 (POSIX)
    import tempfile  # noqa: PLC0415

    for domain in pool:
        handle = open(Path(tempfile.gettempdir()) / f"fishuav-ros-domain-{domain}.lock", "a")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError(f"every ROS domain id in {pool.start}:{pool.stop} is taken on {socket.gethostname()}")


@contextlib.contextmanager
def restored_environ() -> Iterator[None]:
    """Put ``os.environ`` back afterwards (``run_ros`` exports the run's domain and DDS profile)."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _worker_name() -> str:
    try:
        from distributed import get_worker  # noqa: PLC0415

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def run_task(spec: RunSpec) -> dict[str, Any]:
    """Fly one run as ``python -m fishuav_swarm.run`` would; a record for the run log (never raises)."""
    start = time.perf_counter()
    record: dict[str, Any] = {"key": spec.key, "cell": spec.cell, "seed": spec.seed, "status": "ok", "error": None,
                              "worker": _worker_name(), "host": socket.gethostname(), "pid": os.getpid(),
                              "started_at": time.time()}
    try:
        args = run.build_parser().parse_args(spec.run_argv())
        duration = run.run_duration(args, spec.config)
        if spec.engine == "ros":
            with _GRAPH_LOCK, domain_lease(domain_pool(spec.domain_ids)) as domain, restored_environ():
                args.domain_id = record["domain_id"] = domain
                summary = run.fly(args, spec.config, spec.run_dir, duration)
        else:
            import numba  # noqa: PLC0415

            numba.set_num_threads(1)  # a worker per core: no vehicle thread pool on top (results do not change)
            summary = run.fly(args, spec.config, spec.run_dir, duration)
        if summary.get("interrupted"):
            record["status"] = "interrupted"  # not logged: the next sweep flies it again
        if spec.run_dir is not None:
            record["run_dir"] = spec.run_dir
        record["summary"] = summary
    except Exception as exc:  # noqa: BLE001 (a failing run is recorded, the sweep goes on)
        record.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    record["wall_s"] = time.perf_counter() - start
    record["finished_at"] = time.time()
    return record


# --- the run log -------------------------------------------------------------------------------------------------

def read_log(path: Path) -> dict[str, dict[str, Any]]:
    """Key -> record of every run in the log (the last record of a key wins; a torn last line is ignored)."""
    records: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return records
    with open(path) as f:
        for line in f:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by a kill: that run was not recorded
            if isinstance(record, dict) and "key" in record:
                records[record["key"]] = record
    return records


class RunLog:
    """The append-only JSON-lines log: one line per finished run, flushed to disk before the next."""

    def __init__(self, path: Path) -> None:
        self.path = path
        torn = path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n")
        self._file = open(path, "a")  # noqa: SIM115
        if torn:
            self._file.write("\n")  # a kill cut the last line: start the next on its own

    def append(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, default=_jsonable) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


# --- progress ----------------------------------------------------------------------------------------------------

def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


class SweepProgress:
    """runs done / total, failures and ETA on one terminal line; nothing when the stream is not a terminal."""

    def __init__(self, total: int, resumed: int, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.total, self.resumed, self.done, self.failed = total, resumed, 0, 0
        self.start = time.perf_counter()
        self.draw()

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self.draw()

    def draw(self) -> None:
        if not self.enabled:
            return
        finished = self.resumed + self.done
        frac = finished / self.total if self.total else 1.0
        elapsed = time.perf_counter() - self.start
        eta = _clock(elapsed / self.done * (self.total - finished)) if self.done else "?"
        self.stream.write(f"\rsweep [{'#' * int(30 * frac):<30}] {finished}/{self.total} runs"
                          + (f" ({self.resumed} resumed)" if self.resumed else "")
                          + f"  {self.failed} failed  ETA {eta}   ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# --- running a plan ----------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SweepResult:
    total: int
    resumed: int = 0
    ran: int = 0
    failed: int = 0
    lost: int = 0
    interrupted: bool = False
    startup_s: float = 0.0  # cluster start / connect
    run_s: float = 0.0  # first submission to last result
    workers: int = 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, or of an embedded LocalCluster (a process per core)."""
    import logging  # noqa: PLC0415

    from distributed import Client, LocalCluster  # noqa: PLC0415

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    import dask  # noqa: PLC0415

    count = workers or len(os.sched_getaffinity(0))
    # no dashboard, so no use for the workers' statistical profiler (a stack sample every 10 ms): off
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        # the worker processes inherit an ignored SIGINT: Ctrl-C (sent to the whole terminal's process group)
        # reaches this process only, which then shuts the cluster down
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR)
        finally:
            signal.signal(signal.SIGINT, previous)
    with cluster, Client(cluster) as client:
        yield client


def run_plan(plan: Plan, specs: list[RunSpec], sweep_dir: Path, *, workers: int | None = None,
             scheduler: str | None = None, retry_failed: bool = False, show_progress: bool = True,
             client: Any = None) -> SweepResult:
    """Run every spec not already in the log on Dask (``client``'s cluster, else that of :func:`dask_client`);
    record each result as it arrives."""
    log_path = sweep_dir / LOG_NAME
    done = read_log(log_path)
    todo = [s for s in specs if s.key not in done or (retry_failed and done[s.key].get("status") != "ok")]
    result = SweepResult(total=len(specs), resumed=len(specs) - len(todo))
    if not todo:
        return result
    progress = SweepProgress(len(specs), result.resumed, enabled=show_progress)
    log = RunLog(log_path)
    start = time.perf_counter()
    futures: list = []
    try:
        count = None if scheduler else min(workers or len(os.sched_getaffinity(0)), len(todo))
        with contextlib.nullcontext(client) if client is not None else dask_client(count, scheduler) as client:
            from distributed import as_completed  # noqa: PLC0415

            result.workers = len(client.scheduler_info().get("workers", {}))
            result.startup_s = time.perf_counter() - start
            start = time.perf_counter()
            by_key = {s.key: s for s in todo}
            futures = [client.submit(run_task, s, key=f"fishuav-run-{s.key}", pure=False) for s in todo]
            for future in as_completed(futures):
                spec = by_key[future.key.removeprefix("fishuav-run-")]
                try:
                    record = future.result()
                except Exception as exc:  # noqa: BLE001
                    if future.status == "cancelled" or type(exc).__name__ in ("CancelledError", "FutureCancelledError"):
                        result.lost += 1  # the cluster went away: not recorded, the next sweep flies it
                        continue
                    # KilledWorker: the run took its worker down (distributed.scheduler.allowed-failures times)
                    record = {"key": spec.key, "cell": spec.cell, "seed": spec.seed, "status": "error",
                              "error": f"{type(exc).__name__}: {exc}", "worker": None, "wall_s": None}
                if record["status"] == "interrupted":
                    result.lost += 1
                    continue
                log.append(record)
                result.ran += 1
                result.failed += record["status"] != "ok"
                progress.update(record["status"] != "ok")
            result.run_s = time.perf_counter() - start
    except KeyboardInterrupt:
        result.interrupted = True
        for future in futures:
            with contextlib.suppress(Exception):
                future.cancel()
    finally:
        progress.close()
        log.close()
    return result


# --- runs.csv, table.md, figures ---------------------------------------------------------------------------------

def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts -> dotted keys (lists stay values)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _cell_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int | str):
        return str(value)
    return json.dumps(value, default=_jsonable)


def parse_cell(text: str) -> Any:
    """A runs.csv cell back to its value (exactly: floats are written with ``repr``)."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        with contextlib.suppress(ValueError):
            return kind(text)
    if text[0] in "[{\"":
        with contextlib.suppress(json.JSONDecodeError):
            return json.loads(text)
    return text


def csv_rows(plan: Plan, specs: list[RunSpec], records: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per recorded run of the plan, in grid order: swept values, seed, key, status, summary keys."""
    rows = []
    for spec in specs:
        record = records.get(spec.key)
        if record is None:
            continue
        row = dict(spec.cell)
        row.update(seed=spec.seed, key=spec.key, status=record.get("status"), error=record.get("error"),
                   wall_s=record.get("wall_s"), worker=record.get("worker"))
        row.update(flatten(record.get("summary") or {}))
        rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict[str, Any]], first: list[str]) -> None:
    columns = list(first)
    for row in rows:
        columns += [c for c in row if c not in columns]
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell_value(row.get(c)) for c in columns])
    tmp.replace(path)


def read_csv(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as f:
        return [{k: parse_cell(v) for k, v in row.items()} for row in csv.DictReader(f)]


def student_t(values: list[float]) -> tuple[float, float, int] | None:
    """(mean, half-width of the 95 % Student-t interval, n) of the finite values; half-width nan for n = 1."""
    values = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(values)
    if n == 0:
        return None
    mean = sum(values) / n
    if n == 1:
        return mean, math.nan, 1
    from scipy.special import stdtrit  # noqa: PLC0415 (the Student-t quantile; scipy.stats imports slowly)

    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, float(stdtrit(n - 1, 0.975)) * sd / math.sqrt(n), n


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float, float]:
    """(rate, low, high): the Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return math.nan, math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


def _ratio(row: dict[str, Any], which: str) -> float | None:
    diffusion, noncoop = row.get(f"msd.{which}.diffusion"), row.get(f"msd.{which}.noncooperative")
    if diffusion is None or not noncoop:
        return None
    return float(diffusion) / float(noncoop)


def _captures(row: dict[str, Any]) -> int | None:
    captured = row.get("captured")
    return len(captured) if isinstance(captured, list) else None


# metric name -> (label, value of a row); success is a rate (Wilson), the others means (Student t)
METRICS: dict[str, tuple[str, Any]] = {
    "success": ("success rate", lambda r: bool(r.get("reached")) and _captures(r) == 0),
    "reach_time": ("reach time (s)", lambda r: r.get("reach_time_s")),
    "survivors": ("survivors", lambda r: r.get("survivors")),
    "captures": ("captures", _captures),
    "min_separation": ("min separation (m)", lambda r: r.get("min_separation_m")),
    "msd_ratio_target": ("MSD ratio target (diff/nc)", lambda r: _ratio(r, "target")),
    "msd_ratio_attacker": ("MSD ratio attacker (diff/nc)", lambda r: _ratio(r, "attacker")),
}


def _value_id(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=_jsonable)


def cell_stats(plan: Plan, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per grid cell: the values, run counts and each metric's interval."""
    out = []
    for cell in cells(plan):
        ids = {k: _value_id(v) for k, v in cell.items()}
        mine = [r for r in rows if all(_value_id(r.get(k)) == i for k, i in ids.items())]
        ok = [r for r in mine if r.get("status") == "ok"]
        stats: dict[str, Any] = {"cell": cell, "runs": len(mine), "ok": len(ok), "failed": len(mine) - len(ok)}
        for name, (_, value) in METRICS.items():
            values = [value(r) for r in ok]
            if name == "success":
                stats[name] = wilson(sum(bool(v) for v in values), len(values))
            else:
                stats[name] = student_t([v for v in values if v is not None])
        out.append(stats)
    return out


def _pm(interval: tuple[float, float, int] | None, digits: int = 3, count: bool = False) -> str:
    if interval is None:
        return "–"
    mean, half, n = interval
    text = f"{mean:.{digits}g}" + ("" if math.isnan(half) else f" ± {half:.2g}")
    return text + (f" ({n})" if count else "")


def write_table(path: Path, plan: Plan, stats: list[dict[str, Any]]) -> None:
    attacker = any(s["msd_ratio_attacker"] is not None for s in stats)
    metrics = [m for m in METRICS if m != "success" and (attacker or m != "msd_ratio_attacker")]
    runs = sum(s["runs"] for s in stats)
    failed = sum(s["failed"] for s in stats)
    planned = len(cells(plan)) * len(plan.seeds)
    lines = [
        f"# Sweep: {plan.scenario or 'default scenario'}, {plan.engine} engine, {plan.vehicle} vehicles",
        "",
        f"{runs} of {planned} runs recorded ({failed} failed), {len(plan.seeds)} seeds per cell "
        f"({format_seeds(plan.seeds)}), duration {plan.duration or 'T_max'} s.",
        "Each entry: mean ± half-width of the 95 % Student-t confidence interval over the cell's successful runs "
        "(t quantile with n − 1 degrees of freedom; no interval for n = 1). Reach time over the runs that reached "
        "(their count in brackets). Success = reached the target with no capture, 95 % Wilson score interval. "
        "MSD ratio = time-mean MSD of the diffusion estimate / that of the non-cooperative one (< 1: cooperation "
        "helps).",
        "",
    ]
    head = [*plan.sets, "runs", "failed", "success [95 % Wilson]", *(METRICS[m][0] for m in metrics)]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for s in stats:
        rate, low, high = s["success"]
        success = "–" if math.isnan(rate) else f"{rate:.2f} [{low:.2f}, {high:.2f}]"
        values = [_pm(s[m], count=(m == "reach_time")) for m in metrics]
        lines.append("| " + " | ".join([*(str(v) for v in s["cell"].values()), str(s["runs"]), str(s["failed"]),
                                         success, *values]) + " |")
    path.write_text("\n".join(lines) + "\n")


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def write_figures(fig_dir: Path, plan: Plan, stats: list[dict[str, Any]]) -> list[Path]:
    """Each metric against each swept parameter (95 % bands, a line per value of the other swept parameters), and
    the success-rate heatmap of a two-parameter sweep (a ``--set`` of one value is no swept parameter)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig_dir.mkdir(parents=True, exist_ok=True)
    written = []
    attacker = any(s["msd_ratio_attacker"] is not None for s in stats)
    metrics = [m for m in METRICS if attacker or m != "msd_ratio_attacker"]
    keys = [k for k, v in plan.sets.items() if len(v) > 1]  # swept; a single value is a fixed override
    for param in keys:
        values = plan.sets[param]
        xs = values if _numeric(values) else list(range(len(values)))
        others = [k for k in keys if k != param]
        groups = list(itertools.product(*(plan.sets[k] for k in others)))
        cols = 4 if len(metrics) > 6 else 3
        rows_n = math.ceil(len(metrics) / cols)
        fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.3 * rows_n), squeeze=False)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            for group in groups:
                fixed = dict(zip(others, group, strict=True))
                series = []
                for x, value in zip(xs, values, strict=True):
                    want = dict(fixed, **{param: value})
                    match = next(s for s in stats if all(_value_id(s["cell"][k]) == _value_id(v)
                                                         for k, v in want.items()))
                    series.append((x, match[metric]))
                if metric == "success":
                    pts = [(x, r[0], r[1], r[2]) for x, r in series if not math.isnan(r[0])]
                else:
                    pts = [(x, m, m - (0 if math.isnan(h) else h), m + (0 if math.isnan(h) else h))
                           for x, iv in series if iv is not None for m, h, _ in [iv]]
                if not pts:
                    continue
                px, mean, low, high = zip(*pts, strict=True)
                label = _cell_text(fixed) or None
                line, = ax.plot(px, mean, marker="o", label=label)
                ax.fill_between(px, low, high, color=line.get_color(), alpha=0.2)
            ax.set_title(METRICS[metric][0], fontsize=10)
            ax.set_xlabel(param)
            if not _numeric(values):
                ax.set_xticks(xs, [str(v) for v in values])
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(metrics):]:
            ax.set_visible(False)
        if others:
            axes.flat[0].legend(fontsize=8)
        fig.suptitle(f"{plan.scenario or ''} sweep: metrics vs {param} (mean, 95 % interval: Student t; success: "
                     "Wilson)", fontsize=11)
        fig.tight_layout()
        path = fig_dir / f"vs_{param}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    if len(keys) == 2:
        (ky, kx) = keys
        grid = [[next(s for s in stats if _value_id(s["cell"][ky]) == _value_id(vy)
                      and _value_id(s["cell"][kx]) == _value_id(vx))["success"] for vx in plan.sets[kx]]
                for vy in plan.sets[ky]]
        fig, ax = plt.subplots(figsize=(1.3 * len(plan.sets[kx]) + 2.5, 0.9 * len(plan.sets[ky]) + 2))
        image = ax.imshow([[c[0] for c in row] for row in grid], vmin=0, vmax=1, cmap="viridis", origin="lower",
                          aspect="auto")
        for i, row in enumerate(grid):
            for j, (rate, low, high) in enumerate(row):
                text = "–" if math.isnan(rate) else f"{rate:.2f}\n[{low:.2f}, {high:.2f}]"
                ax.text(j, i, text, ha="center", va="center", fontsize=8,
                        color="black" if not math.isnan(rate) and rate > 0.6 else "white")
        ax.set_xticks(range(len(plan.sets[kx])), [str(v) for v in plan.sets[kx]])
        ax.set_yticks(range(len(plan.sets[ky])), [str(v) for v in plan.sets[ky]])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        ax.set_title("success rate (reached, no capture) [95 % Wilson]", fontsize=10)
        fig.colorbar(image, ax=ax)
        fig.tight_layout()
        path = fig_dir / "success_heatmap.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def report(sweep_dir: Path) -> list[Path]:
    """table.md and figures/ from ``runs.csv`` and ``sweep.yaml``."""
    plan = Plan.from_file(sweep_dir / PLAN_NAME)
    rows = read_csv(sweep_dir / CSV_NAME)
    stats = cell_stats(plan, rows)
    write_table(sweep_dir / TABLE_NAME, plan, stats)
    return [sweep_dir / TABLE_NAME, *write_figures(sweep_dir / FIGURES_NAME, plan, stats)]


def write_outputs(sweep_dir: Path, plan: Plan, specs: list[RunSpec]) -> list[Path]:
    """runs.csv from the log (the plan's runs only), then the report."""
    rows = csv_rows(plan, specs, read_log(sweep_dir / LOG_NAME))
    write_csv(sweep_dir / CSV_NAME, rows, [*plan.sets, *FIXED_COLUMNS])
    return [sweep_dir / CSV_NAME, *report(sweep_dir)]


# --- command line ------------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m fishuav_swarm.sweep",
        description="Seeded Monte-Carlo sweep of fishuav runs over a parameter grid on Dask (resumable). "
                    "`python -m fishuav_swarm.sweep report DIR` re-makes table.md and figures from DIR/runs.csv.")
    parser.add_argument("--plan", type=Path, default=None,
                        help="a plan file (DIR/sweep.yaml is one); flags given as well override its entries")
    parser.add_argument("--scenario", default=None, metavar="NAME",
                        help="scenario file config/NAME.yaml: " + ", ".join(scenario_names()))
    parser.add_argument("--config", type=Path, default=None,
                        help="a ROS parameter file merged over the scenario (as fishuav_swarm.run --config)")
    parser.add_argument("--seeds", default=None, help="seeds: START:STOP (STOP excluded), a list 1,2,5, or both "
                        "(default 0)")
    parser.add_argument("--set", action="append", default=None, metavar="KEY=V1,V2,...", dest="sets",
                        help="sweep a parameter (dotted key of any block, e.g. attacker.speed_ratio, swarm.n, "
                             "world.wind.gust_std; values as YAML); repeat for a grid (the product)")
    parser.add_argument("--engine", default=None, help="reference (default) or ros")
    parser.add_argument("--vehicle", default=None, help="dynamic (default) or kinematic")
    parser.add_argument("--duration", type=float, default=None, help="cap on simulated time, s (default T_max)")
    parser.add_argument("--layout", default=None, help="ros engine: the run's layout (packed)")
    parser.add_argument("--domain-ids", default=None, metavar="START:STOP",
                        help=f"ros engine: ROS domain ids the concurrent runs of a host take ({DEFAULT_DOMAIN_IDS})")
    parser.add_argument("--out", default=None, help="the sweep directory (run log, runs.csv, table.md, figures)")
    parser.add_argument("--keep-runs", action="store_true", default=None,
                        help="also write each run's directory (CSV files, bag) to DIR/runs/ on the worker's disk")
    parser.add_argument("--workers", type=int, default=None,
                        help="embedded LocalCluster: worker processes, one thread each (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this Dask scheduler's workers instead of a LocalCluster")
    parser.add_argument("--retry-failed", action="store_true", help="fly the runs the log records as failed again")
    parser.add_argument("--quiet", action="store_true", help="no progress bar (there is none off a terminal)")
    return parser


def plan_from_args(args: argparse.Namespace) -> Plan:
    plan = Plan.from_file(args.plan) if args.plan else Plan()
    for name in ("scenario", "engine", "vehicle", "duration", "layout", "out", "keep_runs", "domain_ids"):
        if getattr(args, name) is not None:
            setattr(plan, name, getattr(args, name))
    if args.config is not None:
        plan.config = str(args.config)
    if args.seeds is not None:
        plan.seeds = parse_seeds(args.seeds)
    for item in args.sets or []:
        key, values = parse_set(item)
        plan.sets[key] = values
    if args.workers is not None and args.scheduler:
        raise PlanError("--workers: the cluster at --scheduler has its own workers")
    if args.workers is not None and args.workers < 1:
        raise PlanError(f"--workers: must be >= 1, got {args.workers}")
    return plan


def report_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m fishuav_swarm.sweep report",
                                     description="re-make table.md and figures/ of a sweep from its runs.csv")
    parser.add_argument("dir", type=Path)
    args = parser.parse_args(argv)
    try:
        written = report(args.dir)
    except (PlanError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"  {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["report"]:
        return report_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        plan = plan_from_args(args)
        specs = expand(plan)
    except (PlanError, ConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sweep_dir = Path(plan.out)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    (sweep_dir / PLAN_NAME).write_text(plan.to_yaml())
    previous = signal.signal(signal.SIGTERM, _interrupt)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    started = time.perf_counter()
    try:
        result = run_plan(plan, specs, sweep_dir, workers=args.workers, scheduler=args.scheduler,
                          retry_failed=args.retry_failed, show_progress=not args.quiet)
    except OSError as exc:  # TimeoutError too: no scheduler at --scheduler, or the cluster could not start
        print(f"error: Dask cluster: {exc}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    written = write_outputs(sweep_dir, plan, specs)
    recorded = read_log(sweep_dir / LOG_NAME)
    failed = sum(1 for s in specs if recorded.get(s.key, {}).get("status") not in (None, "ok"))
    missing = sum(1 for s in specs if s.key not in recorded)
    print(f"sweep: {len(specs)} runs ({result.resumed} already done, {result.ran} run now), {failed} failed, "
          f"{missing} missing, {_clock(time.perf_counter() - started)}")
    for path in written:
        print(f"  {path}")
    if result.interrupted:
        print("interrupted: re-run the same command to continue", file=sys.stderr)
        return 130
    if missing:
        print(f"{missing} runs not recorded (the cluster was lost?): re-run the same command to continue",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # the module's own functions, not __main__'s (Dask pickles the task by reference)
    from fishuav_swarm.sweep import main as _main

    sys.exit(_main())
