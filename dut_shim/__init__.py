"""The DUT shim: the INS computer's alignment software, standing in for independent firmware.

Frames in (validated through the wire contract), coarse then fixed-gain fine self-alignment
(Kim & Lyoo 2011), INS state, attitude and diagnostics out. Imports only ``dbc``; it keeps its
own constants and its own wire-to-SI mapping. See README.md in this package for the design.

    shim = Shim(ShimConfig(latitude_rad=..., rate_hz=100.0, gyro_weight_rad=..., accel_weight_mps=...),
                dbc.load("classic"))
    shim.on_frame(frame, now_s)      # every received frame
    frames = shim.tick(now_s)        # once per IMU sample period: due INS frames
"""

from dut_shim.alignment import AlignState, Alignment, coarse_dcm, dcm_from_euler, euler_from_dcm
from dut_shim.config import AlignmentConfig, ConfigError, DitherConfig, FaultConfig, ShimConfig
from dut_shim.runner import RunSummary, run_on_bus
from dut_shim.shim import (
    FAULT_IMPLAUSIBLE, FAULT_IMU_BIT, FAULT_IMU_INVALID, FAULT_SAMPLE_LOSS, FAULT_TIMEOUT, Shim, fault_names,
)
from dut_shim.supervision import StreamState

__all__ = [
    "AlignState", "Alignment", "AlignmentConfig", "ConfigError", "DitherConfig", "FAULT_IMPLAUSIBLE",
    "FAULT_IMU_BIT", "FAULT_IMU_INVALID", "FAULT_SAMPLE_LOSS", "FAULT_TIMEOUT", "FaultConfig", "RunSummary",
    "Shim", "ShimConfig", "StreamState", "coarse_dcm", "dcm_from_euler", "euler_from_dcm", "fault_names",
    "run_on_bus",
]
