"""One UAV as a ROS 2 node (namespace ``uav_<k>``): cmd_vel in, odom out, the core in between.

- subscribes ``/uav_<k>/cmd_vel`` (geometry_msgs/TwistStamped, ``world`` ENU, m/s)
- publishes ``/uav_<k>/odom`` (nav_msgs/Odometry; pose in ``world``, twist in ``uav_<k>/base_link``,
  stamps in simulated time) and ``/uav_<k>/rejected_commands`` (std_msgs/UInt64)

The node is thin: it holds a :class:`~fishuav_dynamics.VehicleBatch` with N = 1 and calls
``hold`` once per step. A lockstep clock calls :meth:`UavNode.tick` (one hold interval, returns
and publishes the odometry); with ``free_run: true`` a wall timer calls it instead.

Parameters: every :class:`~fishuav_dynamics.QuadrotorParams` field as ``vehicle.<field>`` with a
descriptor generated from its metadata, plus ``agent_id``, ``initial_position``, ``hold_interval``,
``free_run`` and ``v_max``. All are read once at start-up (read-only). Load them from
``config/defaults.yaml`` with ``--ros-args --params-file`` or :func:`parameter_overrides_from_yaml`.

Demo: ``python -m fishuav_dynamics.nodes.uav_node [--ros-args -p agent_id:=3 -r __ns:=/uav_3]``.
"""

from __future__ import annotations

import collections
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from std_msgs.msg import Float64MultiArray, UInt64

from fishuav_dynamics import ConfigError, KinematicBatch, QuadrotorParams, VehicleBatch
from fishuav_dynamics.core.paramspec import deep_merge, read_ros_params_yaml
from fishuav_dynamics.core.wind import WindModel, WindParams
from fishuav_msgs_py import codecs, names, qos, records
from fishuav_msgs_py.diagnostics import RejectionDiagnostics
from fishuav_msgs_py.interrupt import DeferredSignals
from fishuav_msgs_py.parameters import ParameterSpec, dataclass_parameter_specs, double_range, overrides_from_tree

VEHICLE_PREFIX = "vehicle"
WIND_PREFIX = "world.wind"
SEED_PARAMETER = "mission.seed"
FLEET_SIZE_PARAMETER = "swarm.n"
VEHICLE_KINDS = ("dynamic", "kinematic")
ANNOUNCE_PERIOD = 0.2  # s (wall), lockstep start-up: initial odometry repeated until the first tick
MAX_AGENT_ID = 2**31 - 1
BURST_LOG_PERIOD = 5.0  # s (wall), reminder period while a burst of bad commands goes on


def vehicle_parameter_specs() -> list[ParameterSpec]:
    """``vehicle.<field>`` for every :class:`QuadrotorParams` field."""
    return dataclass_parameter_specs(QuadrotorParams, VEHICLE_PREFIX)


def wind_parameter_specs() -> list[ParameterSpec]:
    """``world.wind.<field>`` (SPEC §8.4) and ``mission.seed``, the seed of the wind streams."""
    return dataclass_parameter_specs(WindParams, WIND_PREFIX) + [
        _read_only_spec(SEED_PARAMETER, 0, ParameterType.PARAMETER_INTEGER,
                        "seed of the run's random streams (here: the wind's, fishuav_dynamics.core.wind) [1]",
                        integer_range=[IntegerRange(from_value=0, to_value=2**63 - 1, step=1)])]


def _read_only_spec(name: str, default: Any, kind: int, description: str, **constraints: Any) -> ParameterSpec:
    """A read-only parameter of ParameterType ``kind``; ``constraints`` are the other descriptor fields."""
    return ParameterSpec(name, default, ParameterDescriptor(type=kind, description=description, read_only=True,
                                                            **constraints))


def node_parameter_specs(agent_id: int = 0, initial_position: Sequence[float] = (0.0, 0.0, 0.0),
                         hold_interval: float = 0.2, free_run: bool = False, v_max: float = 2.0,
                         lockstep: bool = False, vehicle_kind: str = "dynamic") -> list[ParameterSpec]:
    """The node's own parameters; the arguments are their defaults."""
    agent_ids = [IntegerRange(from_value=0, to_value=MAX_AGENT_ID, step=1)]
    return [
        _read_only_spec("agent_id", int(agent_id), ParameterType.PARAMETER_INTEGER,
                        "UAV index k: topics /uav_<k>/..., frame uav_<k>/base_link [1]", integer_range=agent_ids),
        _read_only_spec("initial_position", [float(v) for v in initial_position], ParameterType.PARAMETER_DOUBLE_ARRAY,
                        "start position, world ENU, in hover facing north [m]",
                        additional_constraints="3 finite values"),
        _read_only_spec("hold_interval", float(hold_interval), ParameterType.PARAMETER_DOUBLE,
                        "simulated time one tick() flies the last good command for, Δt of SPEC §1 [s]",
                        floating_point_range=double_range(0.0, 60.0),
                        additional_constraints="(0, 60], a whole number of vehicle.integrator_step"),
        _read_only_spec("free_run", bool(free_run), ParameterType.PARAMETER_BOOL,
                        "tick on a wall timer every hold_interval (single-vehicle demo) instead of waiting for a "
                        "lockstep clock [bool]"),
        _read_only_spec("v_max", float(v_max), ParameterType.PARAMETER_DOUBLE,
                        "speed envelope: faster cmd_vel commands are scaled down to it [m/s]",
                        floating_point_range=double_range(0.0, 100.0), additional_constraints="(0, 100]"),
        _read_only_spec("lockstep", bool(lockstep), ParameterType.PARAMETER_BOOL,
                        "graph mode: a cmd_vel stamped with the current simulated time flies one hold interval and "
                        "publishes odom (one barrier step) [bool]"),
        _read_only_spec(FLEET_SIZE_PARAMETER, 0, ParameterType.PARAMETER_INTEGER,
                        "fleet size N: a status naming an agent id >= N is rejected as malformed (0 = not known, no "
                        "check) [1]", integer_range=agent_ids),
        _read_only_spec("vehicle_kind", str(vehicle_kind), ParameterType.PARAMETER_STRING,
                        "dynamic (quadrotor cascade) or kinematic (x += dt v, SPEC (4.8))",
                        additional_constraints="one of: dynamic, kinematic"),
    ]


def parameter_overrides_from_yaml(*paths: str | Path) -> list[Parameter]:
    """Read ROS parameter files (``/**: ros__parameters:`` form, later files win) into overrides.

    Only the parameters :class:`UavNode` declares are returned (the ``swarm:``, ``mission:``, ...
    blocks of a shared file are left out); the ``vehicle:`` block is validated against
    :class:`QuadrotorParams` first, so an unknown key or a bad value raises :class:`ConfigError`.
    """
    merged: dict[str, Any] = {}
    for path in paths:
        deep_merge(merged, read_ros_params_yaml(path))
    QuadrotorParams.from_mapping(merged.get(VEHICLE_PREFIX, {}) or {})
    WindParams.from_mapping((merged.get("world") or {}).get("wind") or {})
    return overrides_from_tree(merged, vehicle_parameter_specs() + wind_parameter_specs() + node_parameter_specs())


def format_position(position: Sequence[float]) -> str:
    """A position for the log, rounded to 2 decimals: ``(5.82, 0.16, 0.08)``."""
    return f"({', '.join(f'{v:.2f}' for v in position)})"


def _ns_to_msg(t_ns: int) -> TimeMsg:
    return TimeMsg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


class _Stamp(NamedTuple):
    """The ``sec`` / ``nanosec`` of a stamp without a message object (what the CDR encoder reads)."""

    sec: int
    nanosec: int


def _ns_to_stamp(t_ns: int) -> _Stamp:
    """:func:`_ns_to_msg` for :func:`codecs.odometry_cdr`: the same two integers, no rclpy message built."""
    return _Stamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _time_ns(sim_time: float | Time | TimeMsg) -> int:
    if isinstance(sim_time, Time):
        return sim_time.nanoseconds
    if isinstance(sim_time, TimeMsg):
        return sim_time.sec * 1_000_000_000 + sim_time.nanosec
    if not math.isfinite(sim_time) or sim_time < 0:
        raise ValueError(f"sim_time must be finite and non-negative, got {sim_time!r}")
    return int(round(float(sim_time) * 1e9))


class UavNode(Node):
    """One quadrotor flying its last good world-frame velocity command (SPEC §1–§2).

    Constructor arguments are the defaults of the same-named parameters; overrides (``--ros-args``,
    ``--params-file`` or ``parameter_overrides``) win. ``agent_id`` also names the namespace.
    ``parameter_services=False`` leaves out the six ``~/get_parameters`` ... services (the parameters are
    declared all the same; ``FISHUAV_GRAPH_SERVICES=0``, see ``fishuav_swarm.launch.launcher``).
    """

    def __init__(self, agent_id: int = 0, *, initial_position: Sequence[float] = (0.0, 0.0, 0.0),
                 hold_interval: float = 0.2, free_run: bool = False, v_max: float = 2.0,
                 lockstep: bool = False, vehicle_kind: str = "dynamic",
                 parameter_overrides: list[Parameter] | None = None, context: Context | None = None,
                 cli_args: list[str] | None = None, parameter_services: bool = True) -> None:
        super().__init__(names.UAV_NODE_NAME, namespace=names.uav_namespace(agent_id), context=context,
                         cli_args=cli_args, parameter_overrides=parameter_overrides,
                         automatically_declare_parameters_from_overrides=False,
                         start_parameter_services=parameter_services)
        try:
            self._configure(node_parameter_specs(agent_id, initial_position, hold_interval, free_run, v_max,
                                                 lockstep, vehicle_kind))
        except BaseException:
            self.destroy_node()  # a node that failed to configure leaves nothing behind in the context
            raise

    def _configure(self, node_specs: list[ParameterSpec]) -> None:
        specs = vehicle_parameter_specs() + wind_parameter_specs() + node_specs
        for spec in specs:
            try:
                self.declare_parameter(spec.name, spec.default, spec.descriptor)
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ConfigError(spec.name, str(exc)) from exc
        value = {spec.name: self.get_parameter(spec.name).value for spec in specs}

        self.params = QuadrotorParams.from_mapping(
            {name.split(".", 1)[1]: v for name, v in value.items() if name.startswith(VEHICLE_PREFIX + ".")})
        wind_params = WindParams.from_mapping({name[len(WIND_PREFIX) + 1:]: v for name, v in value.items()
                                               if name.startswith(WIND_PREFIX + ".")}, WIND_PREFIX)
        self.agent_id = int(value["agent_id"])
        self.v_max = float(value["v_max"])
        self.hold_interval = float(value["hold_interval"])
        self.hold_ns = int(round(self.hold_interval * 1e9))  # the lockstep's step in simulated nanoseconds
        self.free_run = bool(value["free_run"])
        self.lockstep = bool(value["lockstep"])
        self.fleet_size = int(value[FLEET_SIZE_PARAMETER])  # 0: not known
        self.vehicle_kind = str(value["vehicle_kind"])
        if self.vehicle_kind not in VEHICLE_KINDS:
            raise ConfigError("vehicle_kind", f"{self.vehicle_kind!r} is not one of {', '.join(VEHICLE_KINDS)}")
        if self.lockstep and self.free_run:
            raise ConfigError("lockstep", "lockstep and free_run exclude each other")
        position = np.asarray(value["initial_position"], dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ConfigError("initial_position", f"expected 3 finite values, got {value['initial_position']!r}")
        if self.v_max <= 0.0:
            raise ConfigError("v_max", f"must be positive, got {self.v_max}")
        if wind_params.enabled and self.vehicle_kind != "dynamic":
            raise ConfigError(WIND_PREFIX, "wind needs vehicle_kind dynamic (the kinematic model has no drag)")
        if wind_params.enabled and self.params.linear_drag <= 0.0:
            raise ConfigError("vehicle.linear_drag", "world.wind acts through drag: set it > 0 or remove the wind")
        # SPEC §8.4: this vehicle's air, interval by interval, the same numbers as the reference engine's
        self.wind = (WindModel(wind_params, int(value[SEED_PARAMETER]), self.params.integrator_step,
                               float(value["hold_interval"])) if wind_params.enabled else None)
        vehicle_class = VehicleBatch if self.vehicle_kind == "dynamic" else KinematicBatch
        self.vehicle = vehicle_class.hover(self.params, position[None, :])
        try:
            if self.vehicle.steps_for(self.hold_interval) == 0:
                raise ValueError(f"must be positive, got {self.hold_interval}")
        except ValueError as exc:
            raise ConfigError("hold_interval", str(exc)) from exc
        if names.agent_from_namespace(self.get_namespace()) != self.agent_id:
            self.get_logger().warning(f"namespace {self.get_namespace()} does not match agent_id {self.agent_id}; "
                                      f"topics follow agent_id ({names.odom_topic(self.agent_id)})")

        self.command_world = np.zeros(3)  # last good command, m/s ENU; hover until one arrives
        self.rejected_by_reason: collections.Counter[str] = collections.Counter()  # commands and statuses
        self.clipped_commands = 0
        self.sim_time_ns = 0
        self._burst_reason: str | None = None
        self._burst_length = 0
        self.child_frame_id = names.base_link(self.agent_id)
        self._agent_ids = np.array([self.agent_id])  # the wind's stream of this vehicle

        self._odom_pub = self.create_publisher(Odometry, names.odom_topic(self.agent_id), qos.ODOM_QOS)
        self._rejected_pub = self.create_publisher(UInt64, names.rejected_commands_topic(self.agent_id),
                                                   qos.COUNTER_QOS)
        self._cmd_sub = self.create_subscription(TwistStamped, names.cmd_vel_topic(self.agent_id),
                                                 self.on_cmd_vel, qos.READER_QOS, raw=True)
        self._rejected_pub.publish(UInt64(data=0))
        self.diagnostics = RejectionDiagnostics(self)
        self._timer = self.create_timer(self.hold_interval, self._on_timer) if self.free_run else None
        self.started = False  # lockstep: the world's first status has been seen
        self.world_tick_ns = -1  # lockstep: simulated time of the latest tick the world announced
        self._pending_command: codecs.Command | None = None
        if self.lockstep:
            self.create_subscription(Float64MultiArray, names.STATUS, self._on_status, qos.STATUS_READER_QOS,
                                     raw=True)
            self._announce = self.create_timer(ANNOUNCE_PERIOD, self._announce_initial_state,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().debug(f"UAV {self.agent_id} in hover at {format_position(position)} m, mode "
                                f"{self.params.mode}, hold {self.hold_interval} s, "
                                f"{'free run' if self.free_run else 'lockstep'}")

    @property
    def rejected_commands(self) -> int:
        """Commands and statuses rejected so far (the count on ``/uav_<k>/rejected_commands``)."""
        return sum(self.rejected_by_reason.values())

    @property
    def sim_time(self) -> float:
        """Simulated time of the current state, s."""
        return self.sim_time_ns * 1e-9

    def odometry(self) -> Odometry:
        """The current state as Odometry, stamped with :attr:`sim_time` (nothing is flown or published)."""
        state = self.vehicle.world()
        return codecs.odometry_from_state(state["position"][0], state["velocity"][0], state["euler"][0],
                                          state["body_rates"][0], _ns_to_msg(self.sim_time_ns), self.child_frame_id)

    def odometry_cdr(self) -> bytes:
        """:meth:`odometry` as CDR bytes (what the lockstep publishes: no message object is built)."""
        state = self.vehicle.world()
        return codecs.odometry_cdr(state["position"][0], state["velocity"][0], state["euler"][0],
                                   state["body_rates"][0], _ns_to_stamp(self.sim_time_ns), self.child_frame_id)

    def tick(self, sim_time: float | Time | TimeMsg | None = None) -> Odometry:
        """Fly the last good command for one hold interval, publish and return the odometry.

        ``sim_time`` is the simulated time at the *end* of the interval, which stamps the odometry
        (seconds, rclpy Time or builtin_interfaces/Time); None continues the node's own clock by
        ``hold_interval``. It may not go backwards.
        """
        t_ns = self.sim_time_ns + self.hold_ns if sim_time is None else _time_ns(sim_time)
        self._fly_until(t_ns)
        msg = self.odometry()
        self._odom_pub.publish(msg)
        return msg

    def _fly_until(self, t_ns: int) -> None:
        """Fly the last good command for one hold interval; the state is then stamped ``t_ns``."""
        if t_ns < self.sim_time_ns:
            raise ValueError(f"sim_time {t_ns * 1e-9} s is before the current {self.sim_time} s")
        if self.wind is not None:
            interval = self.wind.interval(self.sim_time_ns // self.hold_ns, self._agent_ids)
            self.vehicle.hold(self.command_world[None, :], self.hold_interval, interval)
        else:
            self.vehicle.hold(self.command_world[None, :], self.hold_interval)
        self.sim_time_ns = t_ns

    def on_cmd_vel(self, msg: TwistStamped | codecs.Command | bytes) -> None:
        """Keep a good (or clipped) command for the next tick; reject NaN/Inf, wrong frames and bytes that are
        not a TwistStamped (the subscription takes CDR bytes: no message object).

        In lockstep mode a command stamped with the current simulated time then flies one hold
        interval (a bad one flies the last good command, so the barrier never stalls); a command with
        any other stamp is rejected without flying.
        """
        try:
            command = codecs.command_from_twist(msg)
        except codecs.CodecError as exc:
            self._log_bad_command("malformed", f"rejected ({exc})")
            self._rejected_pub.publish(UInt64(data=self.rejected_commands))
            return
        if not self.lockstep:
            self._apply_command(command)
            return
        stamp_ns = command.stamp_ns
        if stamp_ns != self.sim_time_ns:
            self._log_bad_command("off_step", f"stamped {stamp_ns * 1e-9:.3f} s at {self.sim_time:.3f} s; ignored")
            self._rejected_pub.publish(UInt64(data=self.rejected_commands))
            return
        if self.world_tick_ns < self.sim_time_ns:
            self._pending_command = command  # its tick has not been announced yet (topics race): fly it then
            return
        if self._apply_command(command):
            self._pending_command = None
            self._fly_until(self.sim_time_ns + self.hold_ns)  # tick() without building an Odometry object
            self._odom_pub.publish(self.odometry_cdr())

    def _on_status(self, msg: Float64MultiArray | bytes) -> None:
        """The world's tick: a command for step i is flown only once tick i has been announced."""
        try:
            fields = records.decode(records.STATUS, msg)
            step = records.integer(fields["step"], "step")
            dropped = self.agent_id not in records.integers(fields["alive"], "alive", high=self.fleet_size or 2**31)
        except records.RecordError as exc:
            self._log_bad_command(exc.reason, f"status rejected: {exc}")
            return
        if dropped and self.started and fields["done"][0] == 0 and step * self.hold_ns >= self.sim_time_ns:
            self._rejoin(step)
            return
        if step * self.hold_ns != self.sim_time_ns:
            # the world announces tick i only after this vehicle reported its state at t_i
            self._log_bad_command("off_step", f"status for step {step} at {self.sim_time:.3f} s; ignored")
            return
        if not self.started and self.sim_time_ns == 0:
            # the world ticks only once every subscription is matched: repeat the initial state for any reader
            # that matched after the last start-up announcement (duplicates of t_0 are harmless)
            self._odom_pub.publish(self.odometry_cdr())
        self.started = True
        self.world_tick_ns = max(self.world_tick_ns, step * self.hold_ns)
        pending, self._pending_command = self._pending_command, None
        if pending is not None and self.world_tick_ns >= self.sim_time_ns:
            self.on_cmd_vel(pending)

    def _rejoin(self, step: int) -> None:
        """The world ticked ``step`` without this UAV (it was cut off and declared lost, or captured): hold the
        state (a hover-in-place failsafe; the gap is not flown) and report it at the next tick's time, so that
        a lost UAV whose link is back is re-admitted by the world (a captured one is ignored)."""
        if self.sim_time_ns < (step + 1) * self.hold_ns:
            if self.sim_time_ns < step * self.hold_ns:
                self.get_logger().warning(f"the world is at step {step} without this UAV (at t={self.sim_time:.1f} s):"
                                          " holding its state and asking to rejoin")
            self.sim_time_ns = (step + 1) * self.hold_ns
            self._pending_command = None
            self._odom_pub.publish(self.odometry_cdr())

    def _announce_initial_state(self) -> None:
        """Lockstep start-up: repeat the initial odometry until the world's first tick is seen."""
        if self.started or self.sim_time_ns != 0:
            self._announce.cancel()
            return
        self._odom_pub.publish(self.odometry_cdr())

    def _apply_command(self, command: codecs.Command) -> bool:
        """Check and keep a command; False when it was rejected (the last good one stays)."""
        v_world, reason = codecs.decode_cmd_vel(command, self.v_max)
        if v_world is not None:
            self.command_world = v_world
        if reason == codecs.ACCEPTED:
            self._end_burst()
            return True
        if reason == codecs.CLIPPED:
            self.clipped_commands += 1
            detail = f"clipped to {self.v_max} m/s"
        else:
            detail = (f"rejected ({reason}, frame_id {command.frame_id!r}); keeping "
                      f"{self.command_world.round(3).tolist()} m/s")
        self._log_bad_command(reason, detail)
        if reason != codecs.CLIPPED:
            self._rejected_pub.publish(UInt64(data=self.rejected_commands))
        return v_world is not None

    def _log_bad_command(self, reason: str, detail: str) -> None:
        """Count a rejection by reason (/diagnostics); warn once when a burst of bad commands starts, remind
        every BURST_LOG_PERIOD while it lasts."""
        if reason != codecs.CLIPPED:
            self.rejected_by_reason[reason] += 1
            self.diagnostics.update(self.rejected_by_reason)
        if reason != self._burst_reason:
            self._end_burst()
            self._burst_reason = reason
            self.get_logger().warning(f"cmd_vel {detail} (rejected so far: {self.rejected_commands}, "
                                      f"clipped: {self.clipped_commands})")
        else:
            self.get_logger().warning(f"cmd_vel still {reason}: {self._burst_length + 1} in a row",
                                      throttle_duration_sec=BURST_LOG_PERIOD, skip_first=True)
        self._burst_length += 1

    def _end_burst(self) -> None:
        if self._burst_reason is not None and self._burst_length > 1:
            self.get_logger().info(f"cmd_vel burst over: {self._burst_length} commands {self._burst_reason}")
        self._burst_reason, self._burst_length = None, 0

    def _on_timer(self) -> None:
        self.tick()


def main(args: list[str] | None = None) -> int:
    """Free-running single-vehicle demo: hover until a cmd_vel arrives, publish odom every 0.2 s."""
    rclpy.init(args=args)
    node = None
    try:
        node = UavNode(free_run=True)
        executor = EventsExecutor()
        executor.add_node(node)
        # EventsExecutor.spin() of rclpy 7.1.6 holds the GIL in a busy loop and services no timers;
        # spin_once does, and returns to Python so Ctrl-C is seen
        with DeferredSignals() as signals:  # Ctrl-C between callbacks, never inside one
            while rclpy.ok():
                signals.spin_once(executor, timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        print(f"uav_node: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
