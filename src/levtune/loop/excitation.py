"""The as-run loop (model (c)) seen from an excitation's injection point: its frequency responses
from the injected signal to every signal of the loop (config [excitation], docs/excitation.md).

Injection points, as the firmware adds the signal e (``firmware.excitation_c``):

- "gap_sensor": e is added to the gap measurement every gap-loop controller reads (after the
  sensor's delay), gap_read = gap_meas + e. The controller's input over e is the sensitivity
  S = 1/(1 + L) of ISO 14839-3 (the loop broken at the sensor).
- "current_command": e is added to the gap controller's command (after its clamp and the DOB),
  cmd_total = command + e, what the current loop follows from the next gap sample on. gap over
  cmd_total is the plant P the controller drives (current loop, coil and mass, one sample of
  delay), gap/e = P S_u.

Outputs (deviations from the operating point, at the gap-loop samples): "gap" the true gap [m],
"current" [A], "command" the controller's output (the current command, or the state feedback's
voltage), "measured" the gap measurement (the gap, or the sensor block's delayed reading), and
"read" the gap the controllers read (gap_sensor) or "total" the command the current loop follows
(current_command); in a cascade "v@j", the current loop's voltage command at its j-th sample of
each gap sample (``inner_with_voltage_phases``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.loop import blocks as dsc
from levtune.loop import cascade as inner_loops
from levtune.loop.assembly import CASCADES, GAP_SENSOR_INPUT, LoopParts, as_run_blocks
from levtune.loop.lti import StateSpace, external_signals, frequency_response_function, interconnect

INJECTIONS = ("gap_sensor", "current_command")
EXCITATION = "excitation"
"""The name of the injected signal."""


@dataclass(frozen=True)
class InjectionLoop:
    """The closed loop from the injected signal: ``system`` (input EXCITATION, outputs
    ``outputs``), the injection point and what the controllers command ("current" or "voltage")."""

    system: StateSpace
    injection: str
    command_kind: str

    @property
    def outputs(self) -> tuple[str, ...]:
        return self.system.outputs

    @property
    def voltage_phases(self) -> tuple[str, ...]:
        """The outputs that are the voltage command at each current-loop sample of a gap sample."""
        return tuple(name for name in self.outputs if name.startswith("v@"))

    def response(self, name: str, omega) -> np.ndarray:
        """The complex response from the injection to output ``name`` at ``omega`` [rad/s]."""
        return frequency_response_function(self.system, self.outputs.index(name), 0)(omega)


def injection_loop(p: LoopParts, injection: str) -> InjectionLoop:
    """Model (c) of ``p`` with the signal EXCITATION added at ``injection`` (module docstring)."""
    if injection not in INJECTIONS:
        raise ValueError(f"unknown injection {injection!r}; valid: {', '.join(INJECTIONS)}")
    blocks, wiring, command = as_run_blocks(p)
    cascade = p.kind in CASCADES
    phases: list[str] = []
    if cascade and p.cascade is not None:
        blocks[0] = inner_with_voltage_phases(p.cascade, blocks[0])
        phases = [name for name in blocks[0].outputs if name.startswith("v@")]
    dt = blocks[0].dt
    measured = "gap_meas" if any(GAP_SENSOR_INPUT in b.inputs for b in blocks) else "gap"
    if injection == "gap_sensor":
        wiring = {name: [(gain, "gap_read" if signal == measured and name != GAP_SENSOR_INPUT else signal)
                         for gain, signal in feeds] for name, feeds in wiring.items()}
        blocks = [*blocks, dsc.static_block([[1.0, 1.0]], ("inj.meas", "inj.e"), ("gap_read",), dt)]
        wiring.update({"inj.meas": [(1.0, measured)], "inj.e": [(1.0, EXCITATION)]})
        extra = "gap_read"
    else:
        if not cascade:
            raise ValueError("a current-command injection needs a cascade (the state feedback commands the voltage)")
        blocks = [*blocks, dsc.static_block([[1.0, 1.0]], ("inj.cmd", "inj.e"), ("cmd_total",), dt)]
        wiring.update({"inj.cmd": [(1.0, command)], "inj.e": [(1.0, EXCITATION)], "apply.in": [(1.0, "cmd_total")]})
        extra = "cmd_total"
    held = [name for name in external_signals(blocks, wiring) if name != EXCITATION]  # set points: held
    held += [name for b in blocks for name in b.inputs if name not in wiring and name not in held]
    system = interconnect(blocks, wiring, [EXCITATION, *held], ["gap", "current", command, extra, measured, *phases])
    names = ("gap", "current", "command", "read" if injection == "gap_sensor" else "total", "measured", *phases)
    system = StateSpace(system.A, system.B[..., :1], system.C, system.D[..., :1], system.dt, (EXCITATION,), names)
    return InjectionLoop(system, injection, "current" if cascade else "voltage")


def inner_with_voltage_phases(g, lifted: StateSpace) -> StateSpace:
    """The cascade's lifted inner loop (``cascade.inner_loop_lifted``, the block ``lifted``) with
    its voltage command at every current-loop sample j = 0..M-1 of a gap sample as outputs
    "v@j": v[kM + j] = C_v A^j x[k] + (C_v S_j B + D_v) u[k], S_j = sum_{i<j} A^i, the command u
    held over the gap sample (lti.lift's algebra, one output per phase). The same states, A and B."""
    fast = inner_loops.inner_loop_discrete(g, outputs=("gap", "current", "v"))
    factor = round(g.gap_dt / g.current_dt)
    n = fast.n_states
    power, total = np.eye(n), np.zeros((n, n))
    rows_c, rows_d = [], []
    c_v, d_v = fast.C[2:3], fast.D[2:3]
    for _ in range(factor):
        rows_c.append(c_v @ power)
        rows_d.append(c_v @ total @ fast.B + d_v)
        power, total = fast.A @ power, np.eye(n) + fast.A @ total
    names = tuple(f"v@{j}" for j in range(factor))
    return StateSpace(lifted.A, lifted.B, np.vstack([lifted.C, *rows_c]), np.vstack([lifted.D, *rows_d]),
                      lifted.dt, lifted.inputs, (*lifted.outputs, *names))


def measured_quantity(loop: InjectionLoop, omega) -> np.ndarray:
    """What ``levtune simulate --excite`` measures at ``omega``: the sensitivity read/e at the gap
    sensor, the plant (gap measurement over total command) at the current command
    (docs/excitation.md)."""
    if loop.injection == "gap_sensor":
        return loop.response("read", omega)
    return loop.response("measured", omega) / loop.response("total", omega)
