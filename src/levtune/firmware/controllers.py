"""The controllers of a design as the MCU runs them: each part's discrete block (the very object the
as-run analysis discretised, from loop.assembly) with its step-function arguments, operating-point
offsets, clamps and anti-windup states (reference.Block)."""

from __future__ import annotations

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware.reference import Block, Output, Signal
from levtune.loop.lti import StateSpace


def from_reference_form(ss: StateSpace) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """B, D of a (ref, meas) block rewritten for inputs (e, meas): since ref = e + meas,
    B' = [B_ref, B_ref + B_meas] (one float64 addition per entry), D' likewise.

    Returns (B', D', kept column indices); an all-zero column (the measurement of a PI, whose
    columns are exact negatives) is dropped.
    """
    B = np.column_stack([ss.B[:, 0], ss.B[:, 0] + ss.B[:, 1]])
    D = np.column_stack([ss.D[:, 0], ss.D[:, 0] + ss.D[:, 1]])
    keep = tuple(j for j in range(2) if np.any(B[:, j]) or np.any(D[:, j]))
    return B[:, keep], D[:, keep], keep


def cascade_gains(design):
    """The CascadeGains of a cascade design: the paper's, or the current loop and timing of a
    thesis CDM cascade (its ``loop_parts.cascade``); None otherwise."""
    if design.gains is not None:
        return design.gains
    loop = getattr(design, "loop_parts", None)
    return loop.cascade if loop is not None else None


def _ref_meas_block(name, title, analysed, method, ref, meas, offset, unit, outputs, integrators=(),
                    state_names=()):
    """A (ref, meas) controller block rewritten for signals e = ref - meas, y = meas - offset."""
    signals = (Signal("e", ref, meas, description=f"error {ref} - {meas} [{unit}]"),
               Signal("y", meas, offset=offset, description=f"{meas} minus the operating point [{unit}]"))
    B, D, keep = from_reference_form(analysed)
    return Block(name=name, title=title, dt=analysed.dt, method=method, args=((ref, unit), (meas, unit)),
                 signals=tuple(signals[j] for j in keep), outputs=outputs, A=analysed.A, B=B,
                 C=analysed.C, D=D, integrators=integrators, state_names=state_names, analysed=analysed)


def current_block(design) -> Block:
    """Current PI (paper 000 Eqs. 12, 14 or the CDM PI of thesis Table 4.3, with the applied
    gains) at the current-loop sample time, discretised exactly as ``cascade.inner_loop_discrete``.

    v = V_0 + PI(i_ref - i_meas), V_0 = R I_0 (the coil voltage at the operating point, so the
    zero state is the operating point), clamped to +-V_dc; conditional integration.
    """
    from levtune.loop import cascade

    g, cfg = cascade_gains(design), design.config
    analysed = cascade.current_pi(g, g.current_kp, g.current_tn)
    i0 = design.operating_point.bias_current
    vdc = cfg.drive.dc_link
    out = (Output("v", "V", "coil voltage command", offset=g.resistance * i0, clamp=(-vdc, vdc)),)
    return _ref_meas_block("current", "current loop: PI", analysed, g.current_method, "i_ref", "i_meas",
                           i0, "A", out, ((0, 0),), ("integral of K_I e [V]",))


def _current_reference_output(design) -> Output:
    return Output("i_ref", "A", "current reference", offset=design.operating_point.bias_current,
                  clamp=tuple(design.config.drive.current_limits))


def _pid_block(design, p, law) -> Block:
    """Air-gap PID (paper 000 Eq. 37 with the derivative filter and form of the config) at the
    gap-loop sample time: i_ref = I_0 + PID(gap_ref - gap_meas, gap_meas - x0), clamped to
    drive.current_limits; conditional integration of the integral state. Behind an observer
    (``discrete.pid_velocity_block``) the derivative path reads vel_est instead."""
    g, op = p.cascade, design.operating_point
    out = (_current_reference_output(design),)
    if p.observer is None:
        return _ref_meas_block(
            "gap", f"air-gap loop: PID, derivative on {g.derivative_on}", law, g.gap_method, "gap_ref",
            "gap_meas", op.gap, "m", out, ((0, 0),), ("integral of e [m s]", "derivative filter state [m]"))
    # inputs (ref, meas, vel) with B_meas = -B_ref: the error e and the velocity estimate
    B, D = law.B[:, [0, 2]], law.D[:, [0, 2]]
    return Block(
        name="gap", title="air-gap loop: PID, derivative from the observer's velocity estimate",
        dt=law.dt, method=g.gap_method, args=(("gap_ref", "m"), ("gap_meas", "m"), ("vel_est", "m/s")),
        signals=(Signal("e", "gap_ref", "gap_meas", description="error gap_ref - gap_meas [m]"),
                 Signal("v", "vel_est", description="estimated velocity [m/s]")),
        outputs=out, A=law.A, B=B, C=law.C, D=D, integrators=((0, 0),),
        state_names=("integral of e [m s]",), analysed=law,
    )


def _pd_block(design, p, pd) -> Block:
    """The CDM PD (thesis Eq. 3.2) on the measured gap or on the observer's estimates."""
    op = design.operating_point
    title = "air-gap loop: CDM PD, approximate derivative (thesis Eq. 3.2)"
    if pd.inputs == ("pd.ref", "pd.meas"):
        return _ref_meas_block("gap", title, pd, p.pd_method, "gap_ref", "gap_meas", op.gap, "m",
                               (_current_reference_output(design),), (), ("derivative filter state [m]",))
    return Block(  # on the observer's estimates (pd_velocity_block)
        name="gap", title=title + ", on the observer's estimates", dt=pd.dt, method=p.pd_method,
        args=(("gap_ref", "m"), ("gap_est", "m"), ("vel_est", "m/s")),
        signals=(Signal("r", "gap_ref", offset=op.gap, description="gap_ref - x0 [m]"),
                 Signal("p", "gap_est", offset=op.gap, description="gap_est - x0 [m]"),
                 Signal("v", "vel_est", description="estimated velocity [m/s]")),
        outputs=(_current_reference_output(design),), A=pd.A, B=pd.B, C=pd.C, D=pd.D,
        state_names=("filtered velocity [m/s]",), analysed=pd,
    )


def _zero_current(design, analysed, method) -> Block:
    low, high = design.config.actuator.gap_range
    op = design.operating_point
    return Block(
        name="zero_current", title="zero-current loop: integrator", dt=analysed.dt,
        method=method, args=(("i_meas", "A"),),
        signals=(Signal("u", "i_meas", description="measured coil current [A]"),),
        outputs=(Output("gap_corr", "m", "gap reference correction", clamp=(low - op.gap, high - op.gap)),),
        A=analysed.A, B=analysed.B, C=analysed.C, D=analysed.D, integrators=((0, 0),),
        state_names=("-K_r integral of i [m]",), analysed=analysed,
    )


def zero_current_block(design) -> Block | None:
    """Zero-current integrator of paper 000 Fig. 5 at the gap-loop sample time
    (``cascade_blocks``): gap_corr = -K_r * integral(i_meas dt), added to the gap reference. It
    drives the absolute coil current to 0 A (the analysis linearises at I_0; both agree when
    I_0 = 0). The correction is clamped so that x0 + gap_corr stays inside actuator.gap_range."""
    return cascade_blocks(design).get("zero_current")


def _observer_block(design, analysed, method) -> Block:
    op = design.operating_point
    return Block(
        name="observer", title="Luenberger observer of (dx, dx') (ZOH of its dynamics)" if method == "zoh"
        else f"Luenberger observer of (dx, dx') ({method})", dt=analysed.dt, method=method,
        args=(("i_meas", "A"), ("gap_meas", "m")),
        signals=(Signal("i", "i_meas", offset=op.bias_current, description="i_meas - I_0 [A]"),
                 Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")),
        outputs=(Output("gap_est", "m", "estimated air gap", offset=op.gap),
                 Output("vel_est", "m/s", "estimated gap velocity")),
        A=analysed.A, B=analysed.B, C=analysed.C, D=analysed.D,
        state_names=("estimated dx [m]", "estimated dx' [m/s]"), analysed=analysed,
    )


def cascade_blocks(design) -> dict[str, Block]:
    """A cascade's controllers: the blocks of ``assembly.gap_controller`` (the analysed
    objects): the current PI, the observer, the gap law (oscillator PID or CDM PD), the
    zero-current integrator and the DOB with its compensation, those the design has."""
    from levtune.loop.assembly import gap_controller

    p = design.loop_parts
    ctrl, _, _ = gap_controller(p, p.dt)
    by_input = {b.inputs[0].split(".")[0]: b for b in ctrl}
    op = design.operating_point
    out = {"current": current_block(design)}
    if "obs" in by_input:
        out["observer"] = _observer_block(design, by_input["obs"], p.observer_method)
    if "pd" in by_input:
        out["gap"] = _pd_block(design, p, by_input["pd"])
    else:
        out["gap"] = _pid_block(design, p, by_input["pid"])
    if "zc" in by_input:
        out["zero_current"] = _zero_current(design, by_input["zc"], p.zero_current_method)
    if "dob" in by_input:
        dob = by_input["dob"]
        # the compensation i_comp = i_ref - d_hat (static block [1, -1] of the analysis) folded in
        B = np.column_stack([np.zeros(dob.n_states), dob.B])
        D = np.column_stack([np.ones(1), -dob.D])
        out["dob"] = Block(
            name="dob", title="disturbance observer (thesis Eq. 4.20), compensated current command",
            dt=dob.dt, method=p.dob_method, args=(("i_ref", "A"), ("i_applied", "A"), ("gap_meas", "m")),
            signals=(Signal("c", "i_ref", offset=op.bias_current, description="gap controller output - I_0 [A]"),
                     Signal("u", "i_applied", offset=op.bias_current,
                            description="command applied this sample (the previous output) - I_0 [A]"),
                     Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")),
            outputs=(Output("i_cmd", "A", "compensated current command i_ref - d_hat",
                            offset=op.bias_current, clamp=tuple(design.config.drive.current_limits)),),
            A=dob.A, B=B, C=-dob.C, D=D, state_names=("Q filter state 1", "Q filter state 2"), analysed=dob,
        )
    return out


def _state_feedback_blocks(design, p) -> dict[str, Block]:
    """Three-state / zero-power feedback: the blocks of ``assembly.state_feedback_controller``
    (the analysed objects), the observer exported on its own, the rest joined into one
    controller by ``lti.interconnect`` (the current set point i_set is I_0: deviation 0), with
    the set point gap_ref first (three-state feedback, thesis Eq. 3.14)."""
    from levtune.loop.assembly import state_feedback_controller
    from levtune.loop.lti import interconnect

    dt, op, cfg = p.dt, design.operating_point, design.config
    zero_power = p.kind == "zero-power"
    ctrl, wiring = state_feedback_controller(p, dt)
    out = {}
    observer = next((b for b in ctrl if b.inputs[0].startswith("obs.")), None)
    if observer is not None:
        # by identity: list.remove compares with ==, which a StateSpace (numpy fields) cannot do
        ctrl = [b for b in ctrl if b is not observer]
        out["observer"] = _observer_block(design, observer, p.observer_method)
        inputs = ["x_hat", "v_hat", "current"]
        args = [("gap_est", "m"), ("vel_est", "m/s"), ("i_meas", "A")]
        signals = [Signal("p", "gap_est", offset=op.gap, description="gap_est - x0 [m]"),
                   Signal("v", "vel_est", description="estimated velocity [m/s]")]
    else:
        inputs = ["gap", "current"]
        args = [("gap_meas", "m"), ("i_meas", "A")]
        signals = [Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")]
    signals.append(Signal("i", "i_meas", offset=op.bias_current, description="i_meas - I_0 [A]"))
    integrators: tuple[tuple[int, int], ...] = ()
    states = []
    if zero_power:
        integrators = ((0, 0),)
        states.append("x_e, integral of (I_0 - i_meas) [A s]")
    if observer is None:
        states.append("previous gap_meas - x0 (backward difference) [m]")
    if not zero_power:
        inputs.insert(0, "gap_ref")
        args.insert(0, ("gap_ref", "m"))
        signals.insert(0, Signal("r", "gap_ref", offset=op.gap, description="gap_ref - x0 [m]"))
    joined = interconnect(ctrl, wiring, [*inputs, "i_set"], ["v"])
    joined = StateSpace(joined.A, joined.B[:, :-1], joined.C, joined.D[:, :-1], dt, tuple(inputs), joined.outputs)
    title = ("zero-power loop: four-state feedback with the current integral (thesis Eqs. 5.6-5.9)"
             if zero_power else "state feedback: three states (thesis Eq. 3.14)")
    vdc = cfg.drive.dc_link
    out["state_feedback"] = Block(
        name="state_feedback", title=title, dt=dt,
        method=(f"{p.ke_method} (current integral), " if zero_power else "")
        + ("velocity from the observer" if p.observer is not None else "velocity by backward difference"),
        args=tuple(args), signals=tuple(signals),
        outputs=(Output("v", "V", "coil voltage command", offset=op.resistance * op.bias_current,
                        clamp=(-vdc, vdc)),),
        A=joined.A, B=joined.B, C=joined.C, D=joined.D, integrators=integrators, state_names=tuple(states),
        analysed=joined,
    )
    return out


def blocks(design) -> dict[str, Block]:
    """Every controller of a design, by name, in the order the header lists them."""
    p = design.loop_parts
    if p.kind in ("paper-cascade", "cdm-cascade"):
        return cascade_blocks(design)
    if p.kind in ("state-feedback", "zero-power"):
        return _state_feedback_blocks(design, p)
    raise ConfigError(f"levtune cannot export a {p.kind!r} design yet")


LOOPS = {"current": "current", "gap": "gap", "zero-current": "zero_current",
         "state-feedback": "state_feedback", "observer": "observer", "dob": "dob"}
"""``levtune trace --loop`` names and the blocks they run."""


def block_for_loop(design, loop: str) -> Block:
    """The block ``levtune trace --loop LOOP`` runs; ConfigError for an unknown or absent loop."""
    if loop not in LOOPS:
        raise ConfigError(f"unknown loop {loop!r}; valid: {', '.join(LOOPS)}", key="--loop")
    found = blocks(design)
    name = LOOPS[loop]
    if name not in found:
        have = ", ".join(k for k, v in LOOPS.items() if v in found)
        raise ConfigError(f"this config has no {loop} loop (it has: {have})", key="--loop")
    return found[name]
