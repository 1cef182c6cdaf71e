"""The oracle's bound on what its model truly neglects (second order in the small angles).

Pure functions of the oracle's own quantities (no imports from the rest of the oracle). The
derivation is in docs/theory.md section 6, "Neglected second order"; in short, what the model
computes exactly is *not* bounded here: the tilt-to-Euler composition (``_tilt_errors``), the
atan2 of the control rates, the ``Omega sin L`` cross-coupling of the two axes (bench/oracle_loop.py)
and the heading's additivity under a turn about the vertical (``Rz(-a) C`` has heading + a, the
same roll and pitch). What is left:

- the tilt dynamics are linear in ``phi``: the rotation ``exp(-[phi x])`` of the specific force has
  no horizontal second-order term (``[phi x]^2 e_z`` is vertical) and a third-order one
  ``|phi|^2/6`` relative; of the Earth rate and the commanded rate, ``(1/2) [phi x]^2 w`` has a
  horizontal part below ``|phi|^2 Omega cos L`` and the vertical rate enters the horizontal at
  third order, ``|phi|^3 Omega sin L / 6``. Into the heading (divided by ``Omega cos L``) and the
  level: at most ``(1 + |tan L|) |phi|^2``; the level ``|phi|^2``;
- the averaged heading takes atan2 of the mean of vectors that turn with c's azimuth inside the
  window: the angle of a mean of vectors ``m e^(i theta)`` is their m-weighted mean angle up to
  ``delta^3 / 6`` (delta: the spread of theta); the weighting against the plain mean the model
  takes is ``cov(m, theta) / mean m <= (range m / (2 mean m)) (range theta / 2)``, with
  ``range m / mean m <= 2 (|heading| + |w_N / (Omega cos L) - 1|)`` and the azimuth's range over
  the window at most twice the drift term (it is the window mean of a monotone alpha to first
  order, ``|alpha(t) - mean alpha| >= range / 2`` fails only for non-monotone alpha, where the
  bound doubles: we take 4 |drift|); the spread of theta is that range plus the range of the
  instantaneous heading over the window, ``|h(t) - h(t_a)|`` for a monotone history (the settled
  warm-up and gyro terms are exponentials), widened by ``2 |h(t) - h_avg(t)|``.
"""

from __future__ import annotations

import numpy as np


def second_order(*, phi_mag, phi_mag_a, tan_lat: float, h_inst, h_inst_a, h_avg, drift, w_n_rel) -> dict[str, np.ndarray]:
    """Bounds per output ("roll", "pitch", "heading_inst", "heading_avg") of the neglected terms.

    ``phi_mag``: bound on |phi| at t (|phi_E| + |phi_N| + the transient envelopes); ``phi_mag_a``
    the same at the averaging start; ``h_inst``/``h_avg``: the predicted headings, ``h_inst_a`` the
    instantaneous one at the averaging start; ``drift``:
    the azimuth drift term of the averaged heading; ``w_n_rel``: ``|w_N / (Omega cos L) - 1|``.
    """
    phi = np.asarray(phi_mag, float)
    phi_w = np.maximum(phi, phi_mag_a)
    tl = 1.0 + abs(tan_lat)
    h_in = np.asarray(h_inst, float)
    h_av = np.asarray(h_avg, float)
    d = np.abs(np.asarray(drift, float))
    rng_alpha = 4.0 * d
    spread = rng_alpha + np.abs(h_in - h_inst_a) + 2.0 * np.abs(h_in - h_av)
    weighting = (np.abs(h_av) + np.abs(w_n_rel)) * rng_alpha / 2.0
    return {"roll": phi ** 2, "pitch": phi ** 2,
            "heading_inst": tl * phi ** 2,
            "heading_avg": tl * phi_w ** 2 + weighting + spread ** 3 / 6.0}
