"""``python -m fishuav_swarm.run``: fly a scenario and write a run directory.

Exit codes: 0 done (reached or not), 2 invalid configuration or flags (nothing written),
130 interrupted (outputs flushed, ``summary.json`` says so).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, NoReturn

from fishuav_dynamics import ConfigError
from fishuav_swarm.config import RunConfig, check_vehicle_kind, load_config, scenario_names
from fishuav_swarm.outputs import default_run_dir, fork_is_safe, summary_table

LAYOUTS = ("packed", "agent", "node", "single")  # fishuav_swarm.launch.launcher.LAYOUTS (imported lazily)

ANIMATION_MODES = ("background", "wait", "off")  # fishuav_swarm.viz.plot.ANIMATION_MODES (imported lazily)
ENGINES = ("ros", "reference")
LOG_LEVELS = ("debug", "info", "warn", "error")  # fishuav_swarm.launch.graph.LOG_LEVELS (imported lazily)
DEFAULT_ENGINE = "ros"
FIGURE_PROCESS_ENV = "FISHUAV_FIGURE_PROCESS"  # "0": import matplotlib and plot in this process after the run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m fishuav_swarm.run",
        description="Fly the fish-school UAV swarm (SPEC §4.7) and write summary.json, trajectories.csv, "
                    "metrics.csv and config.yaml to the run directory.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--engine", choices=ENGINES, default=DEFAULT_ENGINE,
                        help="reference: in-process synchronous oracle; ros: the ROS 2 node graph")
    parser.add_argument("--scenario", choices=scenario_names(), default=None, metavar="NAME",
                        help="a scenario file config/NAME.yaml: " + ", ".join(scenario_names()) + " (forage: no "
                             "attacker; evade: attacker at (5,5,5); chase: at (-20,-20,-20)); default: the config "
                             "file's, else evade")
    parser.add_argument("--n", type=int, default=None, help="number of UAVs (default 27 from config)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default 7 from config)")
    parser.add_argument("--drop-rate", type=float, default=None,
                        help="radio model: probability that one ATC exchange is lost in a step (default 0)")
    parser.add_argument("--liar", type=int, default=None, metavar="K",
                        help="agent K broadcasts false target/attacker estimates (swarm.liar_offset)")
    parser.add_argument("--resilient", action="store_true",
                        help="gated (resilient) combine of the target/attacker estimates (swarm.resilient_combine)")
    parser.add_argument("--vehicle", choices=("dynamic", "kinematic"), default="dynamic",
                        help="dynamic: quadrotor cascade holds each command for dt; kinematic: x += dt v (4.8)")
    parser.add_argument("--config", type=Path, default=None,
                        help="extra ROS parameter file (/**: ros__parameters:) merged over the scenario")
    parser.add_argument("--out", type=Path, default=None, help="run directory (default runs/<time>-<scenario>)")
    parser.add_argument("--duration", type=float, default=None,
                        help="cap on simulated time in seconds (default: mission.max_time, 300 s)")
    parser.add_argument("--layout", choices=LAYOUTS, default="packed",
                        help="ros engine: packed (agents packed into one worker per core), agent (a process per "
                             "agent), node (a process per node), single (everything in this process)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the run (0-101; default $ROS_DOMAIN_ID or 0); discovery is "
                             "limited to localhost")
    parser.add_argument("--part", default=None, metavar="I/N",
                        help="ros engine, multi-host: this host runs part I of N (contiguous blocks of agent ids); "
                             "part 1 also runs the world, the attacker and writes the outputs. Start every part "
                             "with the same configuration and --domain-id. Discovery leaves localhost: multicast "
                             "on the subnet, or --peers")
    parser.add_argument("--peers", default=None, metavar="ADDR,ADDR",
                        help="with --part: discover the other hosts at these addresses only (ROS_STATIC_PEERS; "
                             "for networks without multicast) plus localhost")
    parser.add_argument("--spawn", choices=("fork", "exec"), default="fork",
                        help="ros engine: fork the workers from one pre-imported, JIT-warmed zygote (shares memory, "
                             "starts fast) or start each as a fresh interpreter")
    parser.add_argument("--discovery", choices=("auto", "simple", "server"), default="auto",
                        help="ros engine: how the participants find each other; server: through a Fast DDS "
                             "discovery server on 127.0.0.1:6600+ROS_DOMAIN_ID (one host; the node layout starts "
                             "4-5x faster); simple: Fast DDS's own; auto: server for the node layout on one host, "
                             "simple otherwise")
    parser.add_argument("--rtf", type=float, default=0.0,
                        help="ros engine: pace the clock to at most this many times real time (0 = as fast as "
                             "it goes)")
    parser.add_argument("--barrier-timeout", type=float, default=10.0,
                        help="ros engine: wall seconds a silent agent is waited for before it is declared lost")
    parser.add_argument("--foxglove", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                        help="ros engine: serve a live Foxglove WebSocket view on 127.0.0.1:PORT (8765 when no "
                             "PORT is given; needs the foxglove extra)")
    parser.add_argument("--no-record", action="store_true",
                        help="do not record the rosbag2 MCAP bag <out>/bag")
    parser.add_argument("--no-plot", action="store_true",
                        help="do not write figures and report.md to <out>/figures at the end (python -m "
                             "fishuav_swarm.plot RUN_DIR makes them later)")
    parser.add_argument("--animation", choices=ANIMATION_MODES, default="background",
                        help="flight.gif: rendered by a detached process after summary.json, the PNG figures and "
                             "report.md are written, so the command returns at once (background; the GIF appears "
                             "in <out>/figures when complete), before the command returns (wait), or not (off)")
    parser.add_argument("--no-animation", action="store_true", help="figures without flight.gif (--animation off)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--log-level", choices=LOG_LEVELS, default="info",
                        help="ros engine: the nodes' ROS log level in every process (debug: per-node detail such "
                             "as each UAV's hover line; rcl's and the RMW's own debug output stays at info)")
    return parser


def resolve(args: argparse.Namespace) -> RunConfig:
    """Flags + files -> a validated configuration (raises ConfigError naming the field)."""
    overrides: dict[str, dict[str, Any]] = {"swarm": {}, "mission": {}}
    if args.n is not None:
        overrides["swarm"]["n"] = args.n
    if args.seed is not None:
        overrides["mission"]["seed"] = args.seed
    if args.drop_rate is not None:
        overrides["swarm"]["drop_rate"] = args.drop_rate
    if args.liar is not None:
        overrides["swarm"]["liar"] = args.liar
    if args.resilient:
        overrides["swarm"]["resilient_combine"] = True
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", f"must be > 0 s, got {args.duration}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        raise ConfigError("--domain-id", f"must be in [0, 101], got {args.domain_id}")
    if not args.rtf >= 0:
        raise ConfigError("--rtf", f"must be >= 0, got {args.rtf}")
    if not args.barrier_timeout > 0:
        raise ConfigError("--barrier-timeout", f"must be > 0 s, got {args.barrier_timeout}")
    if args.peers is not None and args.part is None:
        raise ConfigError("--peers", "only with --part I/N (a multi-host run)")
    if args.part is not None and getattr(args, "discovery", "simple") == "server":
        raise ConfigError("--discovery", "server is for one host; a multi-host part uses simple discovery "
                                         "(simple)")
    if args.part is not None:
        if args.engine != "ros" or args.layout == "single":
            raise ConfigError("--part", "needs --engine ros and a multi-process layout (packed, agent or node)")
        from fishuav_swarm.launch.launcher import Part  # noqa: PLC0415

        try:
            args.part = Part.parse(args.part, args.peers)
        except ValueError as exc:
            raise ConfigError("--part", str(exc)) from None
    config = load_config(args.scenario, args.config, overrides)
    check_vehicle_kind(config, args.vehicle)
    if args.part is not None and config.swarm.n < args.part.count:
        raise ConfigError("--part", f"N = {args.part.count} parts need at least N agents, got n = {config.swarm.n}")
    return config


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM ends a run like Ctrl-C: outputs flushed, summary marked interrupted."""
    raise KeyboardInterrupt


def run_duration(args: argparse.Namespace, config: RunConfig) -> float:
    """The simulated time the run may take: ``--duration`` capped at ``mission.max_time`` (T_max)."""
    return min(args.duration, config.mission.max_time) if args.duration else config.mission.max_time


def fly(args: argparse.Namespace, config: RunConfig, out_dir: Path | None, duration: float) -> dict:
    """Fly the resolved configuration with the engine and options of ``args``; the summary.

    The one call into the engines: :func:`main` and every task of ``fishuav_swarm.sweep`` use it.
    ``fishuav_swarm.launch.launcher.LaunchError`` (ros engine: the graph did not start) passes through.
    """
    if args.engine == "reference":
        from fishuav_swarm.engine.reference import run_reference  # noqa: PLC0415 (keep --help fast)

        return run_reference(config, vehicle=args.vehicle, duration=duration, out_dir=out_dir,
                             show_progress=not args.quiet, record=not args.no_record)
    from fishuav_swarm.launch.graph import LOG_LEVEL_ENV  # noqa: PLC0415
    from fishuav_swarm.launch.launcher import run_ros  # noqa: PLC0415

    level = getattr(args, "log_level", "info")
    previous = os.environ.get(LOG_LEVEL_ENV)
    os.environ[LOG_LEVEL_ENV] = level  # this process and every worker it starts
    try:
        return run_ros(config, vehicle=args.vehicle, layout=args.layout, duration=duration, out_dir=out_dir,
                       show_progress=not args.quiet, rtf=args.rtf, domain_id=args.domain_id,
                       barrier_timeout=args.barrier_timeout, foxglove_port=args.foxglove,
                       record=not args.no_record, part=args.part, spawn=args.spawn,
                       discovery_request=getattr(args, "discovery", "auto"))
    finally:
        if previous is None:
            os.environ.pop(LOG_LEVEL_ENV, None)
        else:
            os.environ[LOG_LEVEL_ENV] = previous


def _plot_log(message: str) -> None:
    """plot_run's messages: where the background GIF will appear on stdout (with the summary), others stderr."""
    background = message.startswith("flight.gif is being rendered")
    print(f"  {message}" if background else f"warning: {message}", file=sys.stdout if background else sys.stderr,
          flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = resolve(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out_dir = args.out or default_run_dir(config.mission.scenario)
    duration = run_duration(args, config)
    figures = _figure_process(args, out_dir)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    # Ctrl-C too, even when a non-interactive shell started us with SIGINT ignored (`cmd &`)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if args.engine == "reference":
            summary = fly(args, config, out_dir, duration)
        else:
            from fishuav_swarm.launch.launcher import LaunchError  # noqa: PLC0415

            try:
                summary = fly(args, config, out_dir, duration)
            except LaunchError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 1
    except BaseException:
        if figures is not None:
            figures.cancel()
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    if "scenario" not in summary:  # a remote part of a multi-host run: the world's host has the outputs
        from fishuav_swarm.launch.launcher import part_summary_line  # noqa: PLC0415

        print(part_summary_line(summary))
        return 130 if summary["interrupted"] else 0
    print(summary_table(summary), flush=True)
    print(f"  run directory          {out_dir}", flush=True)
    if not args.no_plot:
        _plot(out_dir, "off" if args.no_animation else args.animation, figures)
    code = exit_code(summary)
    if code == 1:
        print(f"error: every UAV still flying was lost ({lost_uavs(summary)} barrier timeouts, none survived): the "
              f"graph did not fly this run; its outputs and lost_agents are in {out_dir}", file=sys.stderr)
    return code


def lost_uavs(summary: dict) -> int:
    """How many UAV losses (barrier timeouts, not captures) a summary lists; attackers' entries are strings."""
    return sum(1 for entry in summary.get("lost_agents", []) if isinstance(entry.get("agent"), int))


def exit_code(summary: dict) -> int:
    """The command's exit code for a finished run: 130 interrupted; 1 when no UAV survived and at least one was
    lost (the ROS graph failed, e.g. no agent ever exchanged: the outputs hold no swarm); else 0. A swarm that the
    attackers caught entirely is a result, not a failure: 0."""
    if summary["interrupted"]:
        return 130
    if summary.get("survivors", 1) == 0 and lost_uavs(summary) > 0:
        return 1
    return 0


def _figure_process(args: argparse.Namespace, out_dir: Path):
    """A :class:`~fishuav_swarm.viz.figure_process.FigureProcess` forked now, to import matplotlib (and parse
    ``out_dir``'s CSVs as they are written) while a reference run flies (None: no figures, the ROS engine,
    ``FISHUAV_FIGURE_PROCESS=0`` or no safe fork)."""
    if args.no_plot or args.engine != "reference" or os.environ.get(FIGURE_PROCESS_ENV, "1") == "0":
        return None
    if not fork_is_safe():
        return None
    from fishuav_swarm.viz.figure_process import FigureProcess  # noqa: PLC0415

    try:
        return FigureProcess(_plot_log, out_dir)
    except OSError:  # no fork (resources): the figures are drawn here after the run
        return None


def _plot(out_dir: Path, animation: str, figures) -> None:
    """Figures, report (and GIF) of the run: in the figure process if there is one, else here."""
    start = time.perf_counter()
    try:
        written = None
        if figures is not None:
            from fishuav_swarm.viz.figure_process import FigureError  # noqa: PLC0415

            try:
                written = figures.plot(out_dir, animation)
            except FigureError as exc:
                print(f"warning: figures not written: {exc}", file=sys.stderr)
                return
        if written is None:  # no figure process, or it is gone: plot here
            from fishuav_swarm.viz.plot import plot_run  # noqa: PLC0415 (matplotlib only when plotting)

            written = plot_run(out_dir, animation=animation, log=_plot_log)
        print(f"  figures and report     {written[-1]} ({time.perf_counter() - start:.1f} s)")
    except Exception as exc:  # noqa: BLE001 (a figure must never cost the run its outputs)
        print(f"warning: figures not written: {exc}", file=sys.stderr)


def exit_now(code: int) -> NoReturn:
    """End the process without the interpreter's teardown: measured 0.3 s (CSVs only) to 0.8 s (bag and figures)
    of freeing numba, the ROS message types and matplotlib, after every output is already closed.

    Only when no other non-daemon thread is left (else a normal ``sys.exit``, which waits for them; a daemon
    thread, e.g. a DDS call that never returned, is not waited for by either); the ``atexit`` callbacks still run
    (the bag writer's safety net, logging, multiprocessing, temporary files) and the standard streams are
    flushed. ``python -m fishuav_swarm.run`` ends this way; :func:`main` returns normally.
    """
    main_thread = threading.main_thread()
    if any(t is not main_thread and not t.daemon and t.is_alive() for t in threading.enumerate()):
        sys.exit(code)
    atexit._run_exitfuncs()  # CPython's (private) runner of the callbacks; it empties the list
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    exit_now(main())
