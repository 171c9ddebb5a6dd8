"""Load-disturbance rejection of the loop as run: the gap's response to a step force on the
carrier, and its integrated absolute error (IAE).

The as-run loop, model (c) (``assembly.as_run_blocks``), gets its plant block once more with a
second input, an external force F on the carrier (``blocks.with_force``). A step force is held
constant, so the zero-order-hold discretisation of that input is exact, and so is the lifting of
a cascade's inner loop to the gap-loop rate (its inputs held over each gap sample): the gap at
the gap-loop samples after a step F0 at t = 0 is that of the discrete closed loop
x[k+1] = A x[k] + b F0, y[k] = c x[k] + d F0, from rest.

    IAE = dt sum_k |y[k] - y_inf|,   y_inf = (c (I - A)^-1 b + d) F0,

over a fixed horizon, the rectangle rule on the gap samples. The error is taken from the final
gap y_inf: with integral action on the gap y_inf = 0 and this is the plain IAE of the
load-disturbance step (Hast, Astrom, Bernhardsson & Boyd, "PID design by convex-concave
optimization", ECC 2013, the load-disturbance IAE that JuliaSim's autotuner minimises); a
zero-current or zero-power loop settles, by design, at another gap carrying the load with the
magnets, and its transient to that gap is what is integrated.
"""

from __future__ import annotations

import numpy as np

from levtune.loop import blocks as dsc
from levtune.loop.assembly import CASCADES, LoopParts, as_run_blocks
from levtune.loop.lti import StateSpace, c2d, external_signals, interconnect, is_stable

FORCE = "force"
"""The external force input [N] of the disturbance model."""
LOAD_SHARE = 0.1
"""The step force of the disturbance objective as a share of the carried weight m g [-]."""
GRAVITY = 9.81
"""[m/s^2]."""


def load_step(mass: float) -> float:
    """The step force [N]: LOAD_SHARE of the weight m g of the carried mass [kg]."""
    return LOAD_SHARE * mass * GRAVITY


def _plant_with_force(p: LoopParts, plant: StateSpace) -> StateSpace:
    """The plant block of ``as_run_blocks`` (``plant``) built again with the force input: the
    same states, outputs and first input."""
    if p.kind in CASCADES:
        from levtune.loop.cascade import inner_loop_lifted

        assert p.cascade is not None
        out = inner_loop_lifted(p.cascade, force=FORCE)
    else:
        out = _state_plant_with_force(p)
    return out.named((*plant.inputs, FORCE), plant.outputs)


def _state_plant_with_force(p: LoopParts) -> StateSpace:
    """The voltage-output loops' ZOH coil (outputs gap, velocity, current) with the force input."""
    coil = dsc.coil_plant(p.mass, p.k_i, p.k_x, p.inductance, p.resistance)
    full = StateSpace(coil.A, coil.B, np.eye(3), np.zeros((3, 1)), 0.0, coil.inputs, ("gap", "velocity", "current"))
    return c2d(dsc.with_force(full, p.mass, FORCE), p.dt)


def force_model(p: LoopParts) -> StateSpace:
    """The closed loop as run at the gap-loop rate from the force [N] to the gap deviation [m]
    (one input, one output; module docstring)."""
    blocks, wiring, _ = as_run_blocks(p)
    blocks = [_plant_with_force(p, blocks[0]), *blocks[1:]]
    others = [name for name in external_signals(blocks, wiring) if name != FORCE]
    closed = interconnect(blocks, wiring, [FORCE, *others], ["gap"])
    return StateSpace(closed.A, closed.B[:, :1], closed.C, closed.D[:, :1], closed.dt, (FORCE,), ("gap",))


def force_step_iae(models: list[StateSpace], force: float, samples: int) -> np.ndarray:
    """IAE [m s] of the gap after a step ``force`` [N] over ``samples`` gap samples for each
    of ``models`` (``force_model``, one sample time), inf where a model is unstable. The models
    of equal order are simulated together, one batched product per sample."""
    out = np.full(len(models), np.inf)
    stable = [i for i, m in enumerate(models) if is_stable(m.poles(), m.dt)]
    for n in sorted({models[i].A.shape[0] for i in stable}):
        group = [i for i in stable if models[i].A.shape[0] == n]
        A = np.stack([models[i].A for i in group])
        b = np.stack([models[i].B[:, 0] for i in group]) * force
        c = np.stack([models[i].C[0] for i in group])
        d = np.array([models[i].D[0, 0] for i in group]) * force
        final = np.einsum("pi,pi->p", c, np.linalg.solve(np.eye(n) - A, b[..., None])[..., 0]) + d
        x = np.zeros((len(group), n))
        total = np.zeros(len(group))
        for _ in range(samples):
            total += np.abs(np.einsum("pi,pi->p", c, x) + d - final)
            x = np.einsum("pij,pj->pi", A, x) + b
        out[group] = total * models[group[0]].dt
    return out


__all__ = ["FORCE", "LOAD_SHARE", "force_model", "force_step_iae", "load_step"]
