"""The fault-injecting CAN gateway: between any IMU and any INS computer, faults on live traffic.

``imu-bench gateway --from-interface I --from CH --to-interface J --to CH2 [--faults FILE |
--scenario S] [--record DIR] [--duration S] [--ready-file F]`` forwards every frame in both
directions between two python-can buses and applies the fault kinds of :mod:`bench.faults` to the
IMU -> INS direction (docs/gateway.md is the operator's page).

Modules: ``plan`` (a fault file or a scenario -> faults and triggers, checked against the DBC),
``live`` (the kinds on live frames: the sample index from the SampleCounter, windows from the
first IMU frame or from a trigger read off the bus), ``forward`` (the two forwarding threads, their
counts and latency), ``record`` (``--record DIR``: both sides in candump logs and the manifest),
``kernel`` (the Linux kernel's CAN gateway, ``cangw`` rules for the kinds it can do without a copy
to user space). The command line is :mod:`bench.cli.gateway`.
"""

from bench.gateway.forward import Direction, Gateway, LatencyHistogram
from bench.gateway.live import LiveFaults, TriggerWatch
from bench.gateway.plan import GatewayPlan, Trigger, load_plan, parse_plan, parse_trigger, plan_from_scenario
from bench.gateway.record import FROM_LOG, MANIFEST, TO_LOG, GatewayRecord

__all__ = ["Direction", "FROM_LOG", "Gateway", "GatewayPlan", "GatewayRecord", "LatencyHistogram", "LiveFaults",
           "MANIFEST", "TO_LOG", "Trigger", "TriggerWatch", "load_plan", "parse_plan", "parse_trigger",
           "plan_from_scenario"]
