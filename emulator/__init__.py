"""The IMU emulator: truth -> sensor errors -> quantised rolling counts -> frames on a bus.

A navigation-grade strapdown IMU (ring laser gyros, pendulous accelerometers with I/F
converters) standing still after power-on, as in Kim & Lyoo 2011 (physics brief).

Notation, once: navigation frame n is ENU, body frame b is RFU;
``C_b_n = Rz(-heading) @ Rx(pitch) @ Ry(roll)``; ``omega_ib_b`` is the body's inertial angular
rate and ``f_ib_b`` its specific force, both in b. Inside the math everything is SI without a
suffix (rad, rad/s, m/s, m/s^2, s); any other unit is in the name (``heading_deg``,
``cycle_time_ms``, ``*_ppm``). Time t = 0 at power-on; sample k (k >= 1) covers
``[(k-1) dt, k dt]`` and carries the accumulated counts at ``t = k dt``.

Public API::

    cfg = ImuConfig(latitude_rad=..., gyro=GyroErrors(...), accel=AccelErrors(...), ...)
    gen = ImuGenerator(cfg, numpy.random.default_rng(seed))
    chunk = gen.next_chunk(400)                 # ImuChunk: k, t_s, gyro_counts, accel_counts, truth, status
    tx = Transmitter(bus, dbc.load("classic"), cfg, clock=RealClock(), faults=[...])
    for frame in tx.frames_for_sample(chunk, i): ...   # lock-step
    stats = tx.run_paced(gen, duration_s=60.0, speed=1.0)   # paced, -> TxStats

Physics modules import numpy only; ``emulator.transmitter`` is the only one that imports
python-can. Nothing here reads files or environment variables or creates random generators.
"""

from emulator.config import (
    AccelErrors,
    ConfigError,
    Disturbance,
    Dither,
    GyroErrors,
    ImuConfig,
    TemperatureModel,
    misalignment_matrix,
    validate,
)
from emulator.earth import OMEGA_IE, gravity_mps2, gravity_n, omega_ie_n
from emulator.generator import ImuChunk, ImuGenerator, generate
from emulator.rotation import dcm_from_euler, euler_from_dcm, omega_nb_b_from_euler_rates
from emulator.timing import Clock, LatenessHistogram, RealClock, SimulatedClock
from emulator.transmitter import FrameFault, Transmitter, TxStats

__all__ = [
    "AccelErrors", "Clock", "ConfigError", "Disturbance", "Dither", "FrameFault", "GyroErrors", "ImuChunk",
    "ImuConfig", "ImuGenerator", "LatenessHistogram", "OMEGA_IE", "RealClock", "SimulatedClock",
    "TemperatureModel", "Transmitter", "TxStats", "dcm_from_euler", "euler_from_dcm", "generate", "gravity_mps2",
    "gravity_n", "misalignment_matrix", "omega_ie_n", "omega_nb_b_from_euler_rates", "validate",
]
