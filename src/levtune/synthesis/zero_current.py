"""Zero-current (zero-power) loops.

Paper 000 Fig. 5: the measured current is integrated and subtracted from the air-gap set point,
gap_ref = gap_set - K_r * integral(i dt), so the gap settles where the magnets alone hold the load.
"""

from __future__ import annotations

import numpy as np


def zero_current_pole(gain, k_i, k_x):
    """Slow real pole the zero-current integrator adds, -K_r |k_x| / k_i [rad/s].

    With a tight gap loop the gap follows its reference and the current that holds the load at a
    gap offset dx is di = -k_x/k_i dx (linearised Eq. 19 at rest), so
    d(dx_ref)/dt = -K_r di = -K_r |k_x|/k_i dx_ref.
    """
    return -np.asarray(gain, dtype=float) * np.abs(k_x) / k_i
