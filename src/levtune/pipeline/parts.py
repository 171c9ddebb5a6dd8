"""Thesis 001 (Ahmed 2016) designs in the pipeline: Config -> operating point -> CDM designs ->
closed-loop analyses (models of ``thesis_loops``), the same contract as ``design.design``.

Actuators: "inductance-profile" (L(x) of Eq. 2.23, fitted or given, magnet current i_m of
Sec. 5.2), "c-core" (Eq. 2.6, magnets by Eq. 5.3) and "linearized" (k_i, k_x, L0 given).
Controllers: CDM current PI (Table 4.3), CDM PD (Eqs. 3.2-3.5), three-state feedback
(Eqs. 3.16-3.20), zero-power four-state loop (Eqs. 5.6-5.9), Luenberger observer (Eqs. 4.17-4.18)
and disturbance observer (Eq. 4.20). The as-run discrete loop decides every verdict.

Pure: no file access, no printing. User mistakes raise ConfigError (UnstableDesignError when only
the as-run loop reveals them); marginal designs and broken rules of thumb collect warnings;
facts worth knowing (a solved bias current, a settling gap away from the configured one) notes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from levtune.loop import cascade
from levtune.pipeline import run as dsg
from levtune.plant import profile as ind
from levtune.plant import hybrid as plant
from levtune.synthesis.cdm import (
    cdm_current_pi, cdm_pd, check_stability_limits, default_stability_indices, polynomial_roots,
    stability_limits,
)
from levtune.config import Config
from levtune.errors import ConfigError, UnstableDesignError
from levtune.loop.lti import ss
from levtune.loop.analysis import LoopAnalysis, analyse, stable_at, stable_intervals
from levtune.synthesis.observer import disturbance_observer, luenberger_observer
from levtune.synthesis.state_feedback import three_state_feedback, zero_power_feedback
from levtune.loop.assembly import CASCADES, ThesisLoop, as_run_model, continuous_model, ideal_model, q_bandwidth

CURRENT_LOOP_MIN_PHASE_MARGIN = 45.0
"""Phase margin [deg] below which a CDM current loop is called lightly damped as run."""
TAU_C_RANGE = (0.1, 0.3)
"""Thesis Sec. 4.2.3: the current loop's tau_c is kept at 10-30 % of the gap loop's tau."""
TAU_C_MIN_SAMPLES = 1.0 / (0.1 * 2.2)
"""Thesis Sec. 3.1.3: T = 0.1 T_rc with rise time T_rc = 2.2 tau_c, so tau_c >= 4.55 T."""
OBSERVER_MAX_FRACTION = 0.4
"""Thesis Eq. (4.21): tau_O < 0.2 tau ~ 0.4 tau, and the same for tau_Q (Sec. 4.2.2)."""
SETTLING_GAP_TOLERANCE = 1e-3
"""Relative difference above which the zero-power gap is reported as differing from the
configured gap [-]."""


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class CDMInfo:
    """A loop designed by the coefficient diagram method (thesis Eqs. 3.6-3.12).

    tau [s]; gammas (gamma_1..gamma_{n-1}) [-]; coefficients of the target polynomial matched,
    highest power first (monic, or a_0 = 1 for the observer and the Q filter); stability_limits
    gamma_i* of Eq. (3.8); target_poles: its roots [rad/s].
    """

    tau: float
    gammas: tuple[float, ...]
    coefficients: tuple[float, ...]
    stability_limits: tuple[float, ...]
    target_poles: np.ndarray


@dataclass(frozen=True)
class PDGains:
    """CDM PD i = k_ref x_ref - (k_P + k_D s/(tau_D s + 1)) x (thesis Fig. 3.1, Eqs. 3.2-3.5).
    k_p [A/m], k_d [A s/m], tau_d [s], k_ref [A/m] (inverse DC gain of the loop)."""

    k_p: float
    k_d: float
    tau_d: float
    k_ref: float


@dataclass(frozen=True)
class StateFeedbackDesign:
    """Three-state feedback dv = -(k1 dx + k2 dx' + k3 di) + k_ref x_ref (thesis Eq. 3.14).

    k (k1 [V/m], k2 [V s/m], k3 [V/A]); k_ref [V/m]; tau [s]; sample_time [s]; velocity: where
    the MCU's dx' comes from ("observer" or "backward difference").
    """

    k: tuple[float, float, float]
    k_ref: float
    tau: float
    sample_time: float
    velocity: str


@dataclass(frozen=True)
class ZeroPowerDesign:
    """Zero-power loop dv = -(k1 dx + k2 dx' + k3 di) + k_e x_e, x_e' = i_ref - di (Sec. 5.3).

    k (k1 [V/m], k2 [V s/m], k3 [V/A]); ke: applied k_e [V/(A s)], ke_formula: the Sec. 5.3 value
    (ERRATA 001-4), ke_override: whether the config set ke; tau [s]; gap: where the loop settles
    and was linearised (force balance at the bias current, ERRATA 001-8) [m]; sample_time [s];
    velocity as in StateFeedbackDesign.
    """

    method: str
    k: tuple[float, float, float]
    ke: float
    ke_formula: float
    ke_override: bool
    tau: float
    gap: float
    sample_time: float
    velocity: str


@dataclass(frozen=True)
class ObserverDesign:
    """Luenberger observer of (dx, dx') (thesis Eqs. 4.17-4.18): l1 [1/s], l2 [1/s^2], tau [s],
    poles eig(A - L C) [rad/s]; runs at sample_time [s], discretised by ``discretization``."""

    l1: float
    l2: float
    tau: float
    poles: np.ndarray
    sample_time: float
    discretization: str


@dataclass(frozen=True)
class DOBDesign:
    """Disturbance observer (thesis Eqs. 4.19-4.20): Q(s) = q_num/q_den, Q G_po^-1 =
    qinv_num/qinv_den [A/m] (highest power first), poles [rad/s], Q bandwidth [rad/s];
    without_dob: the as-run loop with the DOB taken out (its effect, for comparison)."""

    tau: float
    q_num: tuple[float, ...]
    q_den: tuple[float, ...]
    qinv_num: tuple[float, ...]
    qinv_den: tuple[float, ...]
    poles: np.ndarray
    bandwidth: float
    sample_time: float
    discretization: str
    without_dob: LoopAnalysis


# ---------------------------------------------------------------------------------------------
# Operating point


def design_kind(config: Config) -> str:
    """"paper-cascade", "cdm-cascade", "state-feedback" or "zero-power"."""
    if config.zero_power is not None:
        return "zero-power"
    return {"oscillator-pid": "paper-cascade", "cdm-pd": "cdm-cascade",
            "state-feedback": "state-feedback"}[config.gap_loop.method]


def actuator_profile(config: Config):
    """The L(x) profile of an "inductance-profile" or "c-core" actuator, and the RationalFit when
    it was fitted from measured points (else None). ConfigError for an unphysical profile."""
    a = config.actuator
    low, high = a.gap_range
    if a.model == "inductance-profile":
        s = a.inductance
        if s.points is not None:
            gap, value = np.array(s.points, dtype=float).T
            try:
                fit = ind.fit_rational_inductance(gap, value, gap_range=(low, high))
            except ValueError as exc:
                raise ConfigError(f"cannot fit L(x) = (p1 x + p2)/(x + q1) to the points: {exc}",
                                  key="actuator.inductance.points") from None
            return fit.profile(s.magnet_current), fit
        profile = ind.RationalInductance(s.p1, s.p2, s.q1, s.magnet_current)
        _check_profile(profile, low, high, "actuator.inductance")
        return profile, None
    c = a.c_core
    coercivity = c.coercivity or 0.0
    if c.magnet_current is not None:  # i_m = 2 H_c l_m / N (ERRATA 001-6) solved for H_c
        coercivity = c.magnet_current * a.coil.turns / (2.0 * c.magnet_thickness)
    profile = ind.CCore(a.coil.turns, c.pole_area, c.core_length, c.core_permeability,
                        c.magnet_thickness, coercivity)
    _check_profile(profile, low, high, "actuator.c_core")
    return profile, None


def _check_profile(profile, low, high, key):
    try:
        ind.check_profile(profile, low, high)
    except ValueError as exc:
        raise ConfigError(f"{exc} (actuator.gap_range); the force -1/2 L'(x) (i + i_m)^2 needs a "
                          "positive L falling with the gap", key=key) from None


def operating_point(config: Config) -> dsg.OperatingPoint:
    """Linearise a thesis actuator (and, for a zero-power loop, any actuator with magnets).

    The configured gap and bias current, the force balance where the bias is omitted (a note
    says so), and for a zero-power loop the force-balance gap at the bias current (default 0,
    the zero-power gap), where the loop settles (ERRATA 001-8).
    """
    a = config.actuator
    zero_power = config.zero_power is not None
    if a.model == "hybrid-circuit":
        return _hybrid_operating_point(config, zero_power)
    weight = a.mass * config.environment.gravity
    # the loop that drives the coil current to zero, if any: it needs a magnet to hold the weight
    outer = "zero_power" if zero_power else ("zero_current" if config.zero_current is not None else None)
    if a.model == "linearized":
        lin = a.linearized
        if outer and lin.magnet_current <= 0:
            _no_magnet(config, outer)
        bias = a.bias_current if a.bias_current is not None else (0.0 if zero_power else np.nan)
        return dsg.OperatingPoint(
            gap=a.gap, bias_current=bias, holding_current=np.nan, force=np.nan, weight=weight,
            k_i=lin.k_i, k_x=lin.k_x, inductance=lin.inductance, resistance=a.coil.resistance,
            mass=a.mass, open_loop_pole=float(plant.open_loop_pole(a.mass, lin.k_x)),
            # with a magnet the coefficients describe the zero-power point: actuator.gap
            zero_current_gap=a.gap if lin.magnet_current > 0 else np.nan,
            circuit_inductance=np.nan, model=a.model, configured_gap=a.gap,
            bias_source="configured" if a.bias_current is not None else (
                "zero power" if zero_power else "not given"),
            magnet_current=lin.magnet_current,
        )
    profile, _ = actuator_profile(config)
    i_m = float(profile.magnet_current)
    zp_gap = float(ind.zero_power_gap(profile, weight)) if i_m > 0 else np.nan
    if outer and i_m <= 0:
        _no_magnet(config, outer)
    if zero_power:
        bias = a.bias_current or 0.0
        _check_total_current(bias, i_m)
        gap = float(ind.balance_gap(profile, weight, bias))
        _check_settling_gap(config, gap, bias)
        source = "configured" if a.bias_current is not None else "zero power"
    else:
        gap = a.gap
        if a.bias_current is None:
            bias, source = float(ind.holding_current(profile, weight, gap)), "force balance"
        else:
            bias, source = a.bias_current, "configured"
        _check_total_current(bias, i_m)
    p = ind.linearise(profile, a.mass, a.coil.resistance, gap, bias)
    k_x = float(p.k_x)
    return dsg.OperatingPoint(
        gap=gap, bias_current=float(bias),
        holding_current=float(ind.holding_current(profile, weight, gap)),
        force=float(ind.profile_force(profile, gap, bias)), weight=weight,
        k_i=float(p.k_i), k_x=k_x, inductance=float(p.inductance), resistance=a.coil.resistance,
        mass=a.mass, open_loop_pole=float(plant.open_loop_pole(a.mass, k_x)),
        zero_current_gap=zp_gap,
        circuit_inductance=float(p.inductance) if a.model == "c-core" else np.nan,
        model=a.model, configured_gap=a.gap, bias_source=source, magnet_current=i_m,
    )


def _hybrid_operating_point(config: Config, zero_power: bool) -> dsg.OperatingPoint:
    a = config.actuator
    if not zero_power:
        return dsg.operating_point(config)
    circuit = dsg.hybrid_circuit(config)
    weight = a.mass * config.environment.gravity
    bias = a.bias_current or 0.0
    # Paper 000 Eqs. (6)-(8): B_air(I, delta) = sqrt(m g mu_0 / A_PM), solved for delta.
    b_hold = np.sqrt(weight * plant.MU0 / circuit.pole_area)
    mmf = circuit.turns * bias * plant.MU0 * circuit.relative_permeability + 2 * circuit.remanence * circuit.thickness
    gap = float((mmf / (2.0 * b_hold) - circuit.thickness) / circuit.relative_permeability)
    _check_settling_gap(config, gap, bias)
    moved = config.model_copy(update={"actuator": a.model_copy(update={"gap": gap, "bias_current": bias}),
                                      "zero_power": None})
    op = dsg.operating_point(moved)
    return replace(op, configured_gap=a.gap, bias_source="configured" if a.bias_current is not None
                   else "zero power", magnet_current=np.nan)


def _no_magnet(config: Config, section: str = "zero_power"):
    a = config.actuator
    where = {"inductance-profile": "actuator.inductance.magnet_current",
             "c-core": "actuator.c_core (magnet_thickness with coercivity or magnet_current)",
             "linearized": "actuator.linearized.magnet_current"}[a.model]
    loop = {"zero_power": "zero-power", "zero_current": "zero-current"}[section]
    raise ConfigError(
        f"a {loop} loop needs a permanent magnet to carry the weight at zero current, and this "
        f"actuator has none (i_m = 0); give the magnet in {where} or remove [{section}]",
        key=section,
    )


def _check_total_current(bias: float, i_m: float):
    if not bias + i_m > 0:
        raise ConfigError(
            f"i0 + i_m = {bias:g} + {i_m:g} = {bias + i_m:g} A: the force -1/2 L'(x) (i + i_m)^2 "
            "and k_i = -L'(x) (i + i_m) need a positive total current (the magnets' field direction)",
            key="actuator.bias_current",
        )


def _check_settling_gap(config: Config, gap: float, bias: float):
    low, high = config.actuator.gap_range
    if not (np.isfinite(gap) and low <= gap <= high):
        shown = f"{gap * 1e3:.4g} mm" if np.isfinite(gap) else "no gap"
        raise ConfigError(
            f"the force balance at i = {bias:g} A (where a zero-power loop settles) is at {shown}, "
            f"outside gap_range [{low * 1e3:g}, {high * 1e3:g}] mm, so the loop has nowhere to settle; "
            "change the magnet, the mass or the bias current, or remove [zero_power]",
            key="zero_power",
        )


# ---------------------------------------------------------------------------------------------
# Designs


def cdm_info(tau: float, gammas, coefficients) -> CDMInfo:
    """CDMInfo of a target polynomial (coefficients highest first)."""
    gammas = tuple(float(g) for g in gammas)
    limits = tuple(float(v) for v in stability_limits(gammas)) if gammas else ()
    coefficients = np.asarray(coefficients, dtype=float)
    return CDMInfo(float(tau), gammas, tuple(float(c) for c in coefficients), limits,
                   polynomial_roots(coefficients))


def _gammas(section, order: int) -> tuple[float, ...]:
    given = getattr(section, "gammas", None)
    return tuple(given) if given is not None else tuple(default_stability_indices(order))


def cdm_current_loop_design(config: Config, op: dsg.OperatingPoint) -> dsg.CurrentLoopDesign:
    """CDM current PI (thesis Table 4.3, ERRATA 001-3) on 1/(L0 s + R), with the applied gains."""
    c = config.current_loop
    gammas = _gammas(c, 2)
    pi = cdm_current_pi(op.inductance, op.resistance, c.tau, gammas[0])
    kp, ki = float(pi.kp), float(pi.ki)
    if not kp > 0:
        raise ConfigError(
            f"tau = {c.tau:g} s gives K_P = {gammas[0]:g} L0/tau - R = {kp:.4g} V/A <= 0: the CDM PI "
            f"would be slower than the coil itself (L0/R = {op.inductance / op.resistance:.4g} s); "
            f"choose tau < {gammas[0] * op.inductance / op.resistance:.4g} s",
            key="current_loop.tau",
        )
    small = c.small_time_constant or 1.0 / config.drive.pwm_frequency
    return dsg.CurrentLoopDesign(
        c.method, kp, kp / ki, c.applied_kp or kp, c.applied_tn or kp / ki, small, c.sample_time,
        tau=c.tau, cdm=cdm_info(c.tau, gammas, pi.target),
    )


def _pd_design(config: Config, op: dsg.OperatingPoint) -> dsg.GapLoopDesign:
    g = config.gap_loop
    gammas = _gammas(g, 3)
    pd = cdm_pd(op.mass, op.k_i, op.k_x, g.tau, gammas)
    gains = PDGains(float(pd.k_p), float(pd.k_d), float(pd.tau_d), float(pd.k_ref))
    return dsg.GapLoopDesign(
        g.method, None, g.sample_time, np.nan, "measurement", np.nan, np.nan,
        tau=g.tau, pd=gains, cdm=cdm_info(g.tau, gammas, pd.target),
    )


def _velocity(config: Config) -> str:
    return "observer" if config.observer is not None else "backward difference"


def _state_feedback_design(config: Config, op: dsg.OperatingPoint):
    g = config.gap_loop
    gammas = _gammas(g, 3)
    sf = three_state_feedback(op.mass, op.k_i, op.k_x, op.inductance, op.resistance, g.tau, gammas)
    gap = dsg.GapLoopDesign(g.method, None, g.sample_time, np.nan, "", np.nan, np.nan,
                            tau=g.tau, cdm=cdm_info(g.tau, gammas, sf.target))
    k = (float(sf.k1), float(sf.k2), float(sf.k3))
    return gap, StateFeedbackDesign(k, float(sf.k_ref), g.tau, g.sample_time, _velocity(config))


def _zero_power_design(config: Config, op: dsg.OperatingPoint):
    z = config.zero_power
    gammas = _gammas(z, 4)
    zp = zero_power_feedback(op.mass, op.k_i, op.k_x, op.inductance, op.resistance, z.tau, gammas,
                             k_e=z.ke)
    design = ZeroPowerDesign(
        z.method, (float(zp.k1), float(zp.k2), float(zp.k3)), float(zp.k_e), float(zp.k_e_formula),
        z.ke is not None, z.tau, op.gap, z.sample_time, _velocity(config),
    )
    return design, cdm_info(z.tau, gammas, zp.target)


def _observer_design(config: Config, op: dsg.OperatingPoint, dt: float):
    o = config.observer
    gammas = _gammas(o, 2)
    ob = luenberger_observer(op.mass, op.k_i, op.k_x, o.tau, gammas[0])
    block = ss(ob.a, ob.b, ob.c, ob.d, inputs=("obs.i", "obs.y"), outputs=("x_hat", "v_hat"))
    design = ObserverDesign(float(ob.l1), float(ob.l2), o.tau, ob.poles, dt, o.discretization)
    return design, block, cdm_info(o.tau, gammas, ob.target)


def _dob_parts(config: Config, op: dsg.OperatingPoint):
    d = config.dob
    gammas = _gammas(d, 2)
    dob = disturbance_observer(op.mass, op.k_i, op.k_x, d.tau, gammas[0])
    block = ss(dob.a, dob.b, dob.c, dob.d, inputs=("dob.u", "dob.y"), outputs=("d_hat",))
    return dob, block, cdm_info(d.tau, gammas, dob.q_den)


# ---------------------------------------------------------------------------------------------
# Pipeline


@dataclass(frozen=True)
class _Parts:
    """Everything designed before the analysis (see ``_assemble``)."""

    kind: str
    op: dsg.OperatingPoint
    cur: dsg.CurrentLoopDesign | None
    gap: dsg.GapLoopDesign | None
    sf: StateFeedbackDesign | None
    zp: ZeroPowerDesign | None
    obs: ObserverDesign | None
    dob: object
    zc: dsg.ZeroCurrentDesign | None
    gains: cascade.CascadeGains | None
    cdm: dict
    loop: ThesisLoop


def assemble(config: Config) -> _Parts:
    """Operating point, every loop's design and the ThesisLoop the models are built from."""
    kind = design_kind(config)
    check_structure(config, kind)
    op = dsg.operating_point(config)
    cdm: dict[str, CDMInfo] = {}
    cur = gap = sf = zp = obs = None
    zc = dsg._zero_current_design(config, op)
    gains = None
    if kind == "paper-cascade":
        cur = dsg.current_loop_design(config, op)
        gap = dsg.gap_loop_design(config, op)
        gains = dsg.cascade_gains(config, op, cur, gap)
        dt = gap.sample_time
    elif kind == "cdm-cascade":
        cur = dsg.current_loop_design(config, op)
        gap = _pd_design(config, op)
        gains = _cascade_gains(config, op, cur, gap)
        dt = gap.sample_time
    elif kind == "state-feedback":
        gap, sf = _state_feedback_design(config, op)
        dt = gap.sample_time
    else:
        zp, cdm["zero_power"] = _zero_power_design(config, op)
        dt = zp.sample_time
    if cur is not None and cur.cdm is not None:
        cdm["current_loop"] = cur.cdm
    if gap is not None and gap.cdm is not None:
        cdm["gap_loop"] = gap.cdm
    observer_block = dob_block = dob = None
    if config.observer is not None:
        obs, observer_block, cdm["observer"] = _observer_design(config, op, dt)
    if config.dob is not None:
        dob, dob_block, cdm["dob"] = _dob_parts(config, op)
    loop = ThesisLoop(
        kind=kind, mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance,
        resistance=op.resistance, dt=dt, cascade=gains,
        pd=None if gap is None or gap.pd is None else (gap.pd.k_p, gap.pd.k_d, gap.pd.tau_d, gap.pd.k_ref),
        pd_method=config.gap_loop.discretization if config.gap_loop else "tustin",
        gain=sf.k if sf else (zp.k if zp else None), k_ref=sf.k_ref if sf else 0.0, ke=zp.ke if zp else None,
        ke_method=config.zero_power.discretization if zp else "tustin",
        observer=observer_block, observer_method=config.observer.discretization if obs else "zoh",
        dob=dob_block, dob_method=config.dob.discretization if dob is not None else "tustin",
        zero_current_gain=zc.gain if zc else 0.0,
        zero_current_method=config.zero_current.discretization if zc else "tustin",
    )
    return _Parts(kind, op, cur, gap, sf, zp, obs, dob, zc, gains, cdm, loop)


def design(config: Config, *, reference_models: bool = True, allow_unstable: bool = False) -> dsg.Design:
    """Run the pipeline on a config whose controller is a thesis design (see design.design;
    allow_unstable=True turns the as-run refusals into warnings, as there)."""
    parts = assemble(config)
    kind, op, cur, gap, sf, zp, obs = (parts.kind, parts.op, parts.cur, parts.gap, parts.sf,
                                       parts.zp, parts.obs)
    zc, gains, cdm, loop = parts.zc, parts.gains, parts.cdm, parts.loop
    warnings = list(dsg._operating_point_checks(config, op))
    notes = list(_operating_point_notes(config, op, kind))
    warnings += _rule_warnings(config, kind, cur, gap, zp, cdm)

    current_analysis, bandwidth = None, np.nan
    step_applied = step_computed = None
    if gains is not None:
        current_analysis, bandwidth = cascade.current_loop_analysis(gains)
        if not current_analysis.stable:
            message = current_unstable_message(config, cur, current_analysis)
            if not allow_unstable:
                raise UnstableDesignError(message, key=current_key(config))
            warnings.append(f"UNSTABLE as run: {message}")
        else:
            warnings += _current_damping_warning(config, cur, current_analysis)
        step_applied = cascade.current_step(gains, cur.applied_kp, cur.applied_tn)
        step_computed = cascade.current_step(gains, cur.kp, cur.tn)
    as_run = analyse(as_run_model(loop))
    if not as_run.stable:
        key = _culprit(config, kind, loop)
        message = unstable_message(config, kind, loop, as_run, key)
        if not allow_unstable:
            raise UnstableDesignError(message, key=key)
        warnings.append(f"UNSTABLE as run: {message}")
    ideal = analyse(ideal_model(loop)) if reference_models else None
    continuous = analyse(continuous_model(loop)) if reference_models else None
    message = dsg.marginal_warning(as_run, ideal, "idealised CDM design model")
    if message:
        warnings.append(message)
    dob_design = dob_result(config, parts)
    if zp is not None and zp.ke_override:
        notes.append(f"zero_power.ke = {zp.ke:g} V/(A s) applied (override); the Sec. 5.3 formula "
                     f"gives {zp.ke_formula:.4g} (ERRATA 001-4); k1, k2, k3 stay the CDM design")
    nan2 = (float("nan"), float("nan"))
    return dsg.Design(
        config=config, operating_point=op, current_loop=cur, gap_loop=gap, zero_current=zc,
        closed_loop=as_run, closed_loop_paper=ideal, closed_loop_continuous=continuous,
        current_loop_analysis=current_analysis, current_loop_bandwidth=bandwidth,
        current_step_applied=step_applied, current_step_computed=step_computed,
        kc_stability_limit=float("nan"), kc_stability_interval=nan2,
        kc_stability_interval_continuous=nan2, gains=None, warnings=tuple(warnings),
        kind=kind, state_feedback=sf, zero_power=zp, observer=obs, dob=dob_design, cdm=cdm,
        notes=tuple(notes), thesis_loop=loop,
    )


def dob_result(config: Config, parts: _Parts) -> DOBDesign | None:
    """The DOB's design with the as-run loop it is taken out of (its effect), or None."""
    dob = parts.dob
    if dob is None:
        return None
    without = analyse(as_run_model(parts.loop.without("dob")))
    return DOBDesign(
        config.dob.tau, tuple(map(float, dob.q_num)), tuple(map(float, dob.q_den)),
        tuple(map(float, dob.qinv_num)), tuple(map(float, dob.qinv_den)), dob.poles,
        q_bandwidth(dob.q_den), parts.loop.dt, config.dob.discretization, without,
    )


def _cascade_gains(config, op, cur, gap) -> cascade.CascadeGains:
    """The current loop and timing of a CDM cascade in the foundation's CascadeGains (the PID
    fields, unused here, are NaN)."""
    nan = float("nan")
    return cascade.CascadeGains(
        mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance, resistance=op.resistance,
        current_kp=cur.applied_kp, current_tn=cur.applied_tn, small_time_constant=cur.small_time_constant,
        k_pid=nan, tn=nan, tv=nan, filter_n=nan, derivative_on="measurement", zero_current_gain=0.0,
        current_dt=cur.sample_time, gap_dt=gap.sample_time,
        current_method=config.current_loop.discretization, gap_method=config.gap_loop.discretization,
    )


def check_structure(config: Config, kind: str):
    """Observer / DOB sections on designs without what they need."""
    if config.observer is not None and kind == "paper-cascade" and config.gap_loop.derivative_on == "error":
        raise ConfigError(
            "with [observer] the oscillator PID's derivative path reads the observer's velocity "
            "estimate, which is the derivative of the measured gap, not of the error; set "
            'gap_loop.derivative_on = "measurement" or remove [observer]', key="gap_loop.derivative_on")
    if config.dob is not None and kind not in CASCADES:
        raise ConfigError(
            "[dob] needs a cascade whose gap controller commands the current (gap_loop method "
            '"oscillator-pid" or "cdm-pd"); this design commands the coil voltage, so there is no '
            "current command u for the DOB to compensate (u = u_c - d_hat on the nominal plant "
            "G_po = X/I)", key="dob")


def _operating_point_notes(config: Config, op, kind: str):
    a = config.actuator
    if op.bias_source == "force balance":
        yield (f"actuator.bias_current omitted: solved the force balance F(I0, x0) = m g at "
               f"{op.gap * 1e3:.4g} mm, I0 = {op.bias_current:.4g} A")
    if kind == "zero-power":
        if abs(op.gap - a.gap) > SETTLING_GAP_TOLERANCE * a.gap:
            yield (f"the zero-power loop settles where the force balance holds at i = {op.bias_current:g} A: "
                   f"{op.gap * 1e3:.4g} mm, not the configured actuator.gap {a.gap * 1e3:.4g} mm; "
                   "linearised there" + (" (ERRATA 001-8)" if a.model == "inductance-profile" else ""))
        if a.model == "linearized":
            yield ("model \"linearized\": k_i, k_x, L0 are taken as the zero-power point's; levtune "
                   "cannot check the force balance")


def rule_warnings(config: Config, parts: _Parts) -> list[str]:
    """The thesis's bandwidth rules and CDM stability limits for the parts of ``parts``."""
    return _rule_warnings(config, parts.kind, parts.cur, parts.gap, parts.zp, parts.cdm)


def _rule_warnings(config: Config, kind, cur, gap, zp, cdm):
    """The thesis's bandwidth rules and CDM stability limits (warnings, exit 0)."""
    out = []
    for key, info in cdm.items():
        check = check_stability_limits(info.gammas) if info.gammas else None
        if check is not None and not check.ok:
            shown = ", ".join(f"gamma_{i} = {info.gammas[i - 1]:g} (limit {info.stability_limits[i - 1]:g})"
                              for i in check.indices)
            out.append(f"{key}.gammas: {shown} at or below the stability limit gamma_i* of thesis "
                       "Eq. 3.8; the CDM target loses its damping there")
    tau = gap.tau if gap is not None else (zp.tau if zp is not None else np.nan)
    if cur is not None and cur.cdm is not None:
        t = config.current_loop.sample_time
        if cur.tau < TAU_C_MIN_SAMPLES * t:
            out.append(f"current_loop.tau = {cur.tau:g} s is shorter than 4.5 T = "
                       f"{TAU_C_MIN_SAMPLES * t:.4g} s (thesis Sec. 3.1.3: T = 0.1 T_rc, T_rc = 2.2 tau_c)")
        if np.isfinite(tau):
            lo, hi = TAU_C_RANGE
            ratio = cur.tau / tau
            if not lo <= ratio <= hi:
                side = "too close to" if ratio > hi else "far below"
                out.append(f"current_loop.tau = {cur.tau:g} s is {ratio:.3g} x gap_loop.tau ({side} it): "
                           f"the thesis keeps tau_c at {lo:g}-{hi:g} tau for bandwidth separation (Sec. 4.2.3)")
    for name in ("observer", "dob"):
        section = getattr(config, name)
        if section is not None and np.isfinite(tau) and section.tau > OBSERVER_MAX_FRACTION * tau:
            loop = "gap_loop.tau" if gap is not None else "zero_power.tau"
            symbol = "tau_O" if name == "observer" else "tau_Q"
            out.append(f"{name}.tau = {section.tau:g} s exceeds {OBSERVER_MAX_FRACTION:g} x {loop} = "
                       f"{OBSERVER_MAX_FRACTION * tau:.4g} s ({symbol} <= 0.2-0.4 tau, thesis Eq. 4.21): "
                       "its lag eats into the loop's phase")
    return out


def current_key(config: Config) -> str:
    c = config.current_loop
    if c.applied_kp is not None or c.applied_tn is not None:
        return "current_loop.applied_kp" if c.applied_kp is not None else "current_loop.applied_tn"
    return "current_loop.tau" if c.method == "cdm" else "current_loop"


def current_unstable_message(config: Config, cur, analysis: LoopAnalysis) -> str:
    worst = float(np.max(np.abs(analysis.poles_z))) if analysis.poles_z is not None else np.nan
    what = (f"CDM PI with tau_c = {cur.tau:g} s (K_P {cur.applied_kp:.4g} V/A, K_I "
            f"{cur.applied_ki:.4g} V/(A s))" if cur.method == "cdm" else
            f"PI (kp {cur.applied_kp:.4g} Ohm, tn {cur.applied_tn:.4g} s)")
    hint = (f"choose tau >= {TAU_C_MIN_SAMPLES * cur.sample_time:.3g} s (thesis: tau_c >= 4.5 T)"
            if cur.method == "cdm" and config.current_loop.applied_kp is None else "lower the gains")
    return (f"the discrete current loop, {what} at {cur.sample_time:g} s with one sample of delay, is "
            f"unstable as run (largest |z| = {worst:.4f}); {hint}")


def _current_damping_warning(config: Config, cur, analysis: LoopAnalysis):
    if cur.cdm is None or analysis.phase_margin_deg >= CURRENT_LOOP_MIN_PHASE_MARGIN:
        return []
    target = float(np.sqrt(cur.cdm.gammas[0]) / 2.0)  # tau^2/g s^2 + tau s + 1: zeta = sqrt(g)/2
    return [f"current loop lightly damped as run: zeta {analysis.dominant.zeta:.2f} (CDM target "
            f"{target:.2f}), phase margin {analysis.phase_margin_deg:.1f} deg, Ms "
            f"{analysis.peak_sensitivity:.2f} with tau_c = {cur.tau:g} s at {cur.sample_time:g} s "
            "and one sample of delay"]


def stable_loop(loop: ThesisLoop) -> bool:
    """Whether the as-run loop is stable at nominal gain (eigenvalues only, no margins)."""
    return bool(stable_at(as_run_model(loop), [1.0])[0])


def _culprit(config: Config, kind: str, loop: ThesisLoop) -> str:
    """The key most responsible for an as-run instability: the DOB or observer when the loop
    is stable without it, the integral-gain override, else the loop's tau."""
    if loop.dob is not None and stable_loop(loop.without("dob")):
        return "dob.tau"
    if loop.observer is not None and stable_loop(loop.without("observer")):
        return "observer.tau"
    cur = config.current_loop
    if (kind == "cdm-cascade" and cur.method == "cdm" and cur.applied_kp is None
            and cur.tau > TAU_C_RANGE[1] * config.gap_loop.tau):
        return "current_loop.tau"  # the bandwidth separation is broken (thesis Sec. 4.2.3)
    if kind == "zero-power":
        z = config.zero_power
        if z.ke is not None:
            formula = zero_power_feedback(loop.mass, loop.k_i, loop.k_x, loop.inductance,
                                          loop.resistance, z.tau, _gammas(z, 4)).k_e_formula
            if stable_loop(replace(loop, ke=float(formula))):
                return "zero_power.ke"
        return "zero_power.tau"
    return "gap_loop.tau"


def unstable_message(config: Config, kind: str, loop: ThesisLoop, as_run: LoopAnalysis, key: str) -> str:
    worst = float(np.max(np.abs(as_run.poles_z)))
    if kind in CASCADES:
        timing = (f"the sampled cascade (gap loop {config.gap_loop.sample_time:g} s, current loop "
                  f"{config.current_loop.sample_time:g} s, one sample of delay each)")
    else:
        timing = f"the sampled {kind} loop ({loop.dt:g} s, voltage applied one sample late)"
    parts = [p for p, block in (("observer", loop.observer), ("DOB", loop.dob)) if block is not None]
    extra = f" with the {' and '.join(parts)}" if parts else ""
    message = f"{timing}{extra} is unstable as run (largest |z| = {worst:.4f})"
    if key == "zero_power.ke":
        return message + "; the Sec. 5.3 formula's k_e is stable: remove the override or change it"
    value = _value(config, key)
    span = 5.0
    intervals = stable_tau_intervals(config, key, span)
    if intervals:
        name = key.split(".")[-1]
        low, high = value / span, value * span

        def shown(lo, hi):
            if lo <= low * (1 + 1e-9):
                return f"{name} < {hi:.3g} s"
            if hi >= high * (1 - 1e-9):
                return f"{name} > {lo:.3g} s"
            return f"{lo:.3g} < {name} < {hi:.3g} s"

        return (f"{message} at {key} = {value:g} s; designs with "
                f"{' or '.join(shown(lo, hi) for lo, hi in intervals)} are stable as run "
                f"(everything else held, {name} scanned from {low:.3g} to {high:.3g} s)")
    return (f"{message} at {key} = {value:g} s, and for every {key} from {value / 5:.3g} to "
            f"{value * 5:.3g} s (everything else held); shorten the sample time")


def _value(config: Config, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(config, section), name))


def stable_tau_intervals(config: Config, key: str, span: float = 5.0, points: int = 31):
    """Intervals of ``key`` (a tau [s]) in [tau/span, tau span], everything else held, whose
    redesign is stable as run: a log scan refined by bisection (error path only)."""
    value = _value(config, key)
    section, name = key.split(".")

    def stable(tau: float) -> bool:
        changed = getattr(config, section).model_copy(update={name: float(tau)})
        try:
            parts = assemble(config.model_copy(update={section: changed}))
            if parts.gains is not None and not analyse_stable_current(parts.gains):
                return False
            return stable_loop(parts.loop)
        except ConfigError:
            return False

    return stable_intervals(stable, np.geomspace(value / span, value * span, points), rel=1e-3)


def analyse_stable_current(gains: cascade.CascadeGains) -> bool:
    """Whether the discrete current loop alone is stable (eigenvalues only)."""
    return bool(stable_at(cascade.current_loop_model(gains), [1.0])[0])

