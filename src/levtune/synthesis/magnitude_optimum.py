"""Inner current-loop designs: PI on the coil 1/(L s + R).

The coefficient-diagram PI of thesis 001 (Table 4.3) lives in cdm.py with the other CDM designs.
"""

from __future__ import annotations

import numpy as np


def magnitude_optimum(inductance, resistance, small_time_constant):
    """Magnitude-optimum PI for 1/(L s + R) with one small lag 1/(T_s s + 1).

    T_N,el = L/R (paper 000 Eq. 12), K_P,el = L/(2 T_s) (Eq. 14; ERRATA 000-2: one small lag,
    T_s = 1/f_PWM). Returns (kp [Ohm], tn [s]).
    """
    inductance = np.asarray(inductance, dtype=float)
    return inductance / (2.0 * np.asarray(small_time_constant, dtype=float)), inductance / resistance
