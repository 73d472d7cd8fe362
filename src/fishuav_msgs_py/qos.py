"""QoS profiles of every fishuav topic, in one place.

- :data:`STATE_QOS` — odometry (``/uav_<k>/odom``, ``/attacker/odom``): reliable, keep last 10,
  volatile. In lockstep every 0.2 s sample feeds the next network step, so none may be dropped;
  depth 10 absorbs a slow subscriber for two simulated seconds; late joiners need no history.
- :data:`COMMAND_QOS` — ``/uav_<k>/cmd_vel``: the same profile as state. Reliable because a lost
  command would make the vehicle fly the previous one for another hold interval.
- :data:`EXCHANGE_QOS` — ``/uav_<k>/diffusion`` writer: reliable, keep last 1, **transient local**: a
  neighbour that subscribes late (the graph changed this step) still receives this step's exchange.
  :data:`EXCHANGE_READER_QOS` is the reader side, keep last 100: with a shallow history a second (hostile)
  writer flooding the topic could displace the genuine sample before it is taken.
- :data:`STATUS_QOS` — ``/swarm/status``: reliable, keep last 1, transient local, so a node that starts
  or re-subscribes late still learns the current tick and who is alive; :data:`STATUS_READER_QOS` is the
  reader side, keep last 100 (a flood of bogus statuses must not displace the genuine tick).
- :data:`ODOM_QOS` — ``/uav_<k>/odom``, ``/attacker/odom``: reliable, keep last 10, **transient local**, read
  with :data:`ODOM_READER_QOS` (keep last 100, transient local): a reader whose match with a vehicle's writer
  completes late (many processes starting at once) still gets the start-up state; older steps it is replayed
  are dropped as late.
- :data:`READER_QOS` — the subscription side of state, command, sensing and estimate topics: the same
  policies with keep last 100, so a flood on a topic (a hostile second writer) cannot push the genuine
  sample of the current step out of the reader's history before it is taken.
- :data:`CLOCK_QOS` — ``/clock`` publisher: reliable, keep last 1, volatile. Only the newest time
  matters. rclpy's own time source subscribes best-effort depth 1, which a reliable publisher
  still serves (a reliable subscriber would not match a best-effort publisher, hence reliable here).
- :data:`DIAGNOSTICS_QOS` — ``/diagnostics``: reliable, keep last 10, volatile (the ROS default profile
  that rqt and Foxglove's diagnostics panels subscribe with); read with :data:`READER_QOS`.
- :data:`COUNTER_QOS` — ``/uav_<k>/rejected_commands``: reliable, keep last 1, transient local,
  so a tool that starts late still sees the current count.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _reliable(depth: int, durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    """Every fishuav profile is reliable keep-last; only depth and durability differ."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=durability)


_DURABLE = DurabilityPolicy.TRANSIENT_LOCAL

STATE_QOS = _reliable(10)
COMMAND_QOS = STATE_QOS
CLOCK_QOS = _reliable(1)
COUNTER_QOS = _reliable(1, _DURABLE)
DIAGNOSTICS_QOS = _reliable(10)
EXCHANGE_QOS = _reliable(1, _DURABLE)
STATUS_QOS = _reliable(1, _DURABLE)
ODOM_QOS = _reliable(10, _DURABLE)
READER_QOS = _reliable(100)
DURABLE_READER_QOS = _reliable(100, _DURABLE)  # the reader side of every transient-local topic
EXCHANGE_READER_QOS = DURABLE_READER_QOS
STATUS_READER_QOS = DURABLE_READER_QOS
ODOM_READER_QOS = DURABLE_READER_QOS
