"""The Linux kernel's CAN gateway (can-gw, can-utils ``cangw``): rules for the kinds it can do."""

from __future__ import annotations

__all__ = ["kernel_rules"]


def kernel_rules(plan, contract, imu, ins) -> list[str]:
    from bench.errors import InputError

    raise InputError("--kernel: not available yet")
