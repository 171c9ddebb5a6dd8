"""The integrator of every simulation path: one classical Runge-Kutta step of the state
(gap x, velocity x', current i) and the energy drawn E, E' = v i, the inputs held over the step.

The numpy engine (engine.py, on arrays along the run axis) and the plain-float path (scalar.py,
one run) call it with their own derivative functions; the same operations in the same order is
what makes the two, and the C kernel written after them, agree bit for bit.
"""

from __future__ import annotations


def rk4(derivatives, plant, gap, vel, cur, energy, voltage, mass, force, h):
    """(x, x', i, E) after one step h [s] of ``derivatives(plant, x, x', i, v, m, F)`` ->
    (x', x'', i')."""
    k1 = derivatives(plant, gap, vel, cur, voltage, mass, force)
    k2 = derivatives(plant, gap + 0.5 * h * k1[0], vel + 0.5 * h * k1[1], cur + 0.5 * h * k1[2], voltage, mass, force)
    k3 = derivatives(plant, gap + 0.5 * h * k2[0], vel + 0.5 * h * k2[1], cur + 0.5 * h * k2[2], voltage, mass, force)
    k4 = derivatives(plant, gap + h * k3[0], vel + h * k3[1], cur + h * k3[2], voltage, mass, force)
    c1, c2, c3 = cur + 0.5 * h * k1[2], cur + 0.5 * h * k2[2], cur + h * k3[2]
    sixth = h / 6.0
    return (gap + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            vel + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            cur + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            energy + sixth * voltage * (cur + 2.0 * c1 + 2.0 * c2 + c3))
