"""Thesis 001 (Ahmed 2016) designs in the pipeline: Config -> operating point -> CDM designs ->
closed-loop analyses (models of ``assembly``), the same contract as ``design.design``.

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

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from levtune.config import Config, required
from levtune.errors import ConfigError
from levtune.loop import cascade
from levtune.loop.analysis import analyse
from levtune.loop.assembly import CASCADES, LoopParts, as_run_model, q_bandwidth
from levtune.loop.lti import StateSpace, ss
from levtune.pipeline.noise import gap_age_samples, gap_delay_samples
from levtune.pipeline.results import CurrentLoopDesign, GapLoopDesign, ZeroCurrentDesign
from levtune.plant.operating_point import OperatingPoint, mass_hint, operating_point, zero_current_gap
from levtune.synthesis.magnitude_optimum import magnitude_optimum
from levtune.synthesis.oscillator_pid import OscillatorPID, oscillator_pid, pd_double_pole, pd_static_error
from levtune.synthesis.zero_current import zero_current_pole

if TYPE_CHECKING:
    from levtune.pipeline.cdm_results import (
        CDMInfo,
        DOBDesign,
        ObserverDesign,
        StateFeedbackDesign,
        ZeroPowerDesign,
    )
    from levtune.synthesis.observer import DisturbanceObserver

# The CDM designs (synthesis.cdm, .observer, .state_feedback) and their results
# (pipeline.cdm_results) are imported where they are designed: the paper cascade, levtune's
# first example, needs none of them, and compiling them and defining their classes costs
# every run of levtune design.

# ---------------------------------------------------------------------------------------------
# Results


# ---------------------------------------------------------------------------------------------
# Operating point


def design_kind(config: Config) -> str:
    """"paper-cascade", "cdm-cascade", "state-feedback" or "zero-power"."""
    if config.zero_power is not None:
        return "zero-power"
    return {"oscillator-pid": "paper-cascade", "cdm-pd": "cdm-cascade",
            "state-feedback": "state-feedback"}[required(config.gap_loop, "gap_loop").method]


# ---------------------------------------------------------------------------------------------
# Designs


def cdm_info(tau: float, gammas, coefficients) -> CDMInfo:
    """CDMInfo of a target polynomial (coefficients highest first)."""
    from levtune.pipeline.cdm_results import CDMInfo
    from levtune.synthesis.cdm import polynomial_roots, stability_limits

    gammas = tuple(float(g) for g in gammas)
    limits = tuple(float(v) for v in stability_limits(gammas)) if gammas else ()
    coefficients = np.asarray(coefficients, dtype=float)
    return CDMInfo(float(tau), gammas, tuple(float(c) for c in coefficients), limits,
                   polynomial_roots(coefficients))


def configured_gammas(section, order: int) -> tuple[float, ...]:
    """The stability indices of a CDM section: its own, or Manabe's defaults for ``order``."""
    from levtune.synthesis.cdm import default_stability_indices

    given = getattr(section, "gammas", None)
    return tuple(given) if given is not None else tuple(default_stability_indices(order))


def cdm_current_loop_design(config: Config, op: OperatingPoint) -> CurrentLoopDesign:
    """CDM current PI (thesis Table 4.3, ERRATA 001-3) on 1/(L0 s + R), with the applied gains."""
    from levtune.synthesis.cdm import cdm_current_pi

    c = required(config.current_loop, "current_loop")
    tau = required(c.tau, "current_loop.tau")
    gammas = configured_gammas(c, 2)
    pi = cdm_current_pi(op.inductance, op.resistance, tau, gammas[0])
    kp, ki = float(pi.kp), float(pi.ki)
    if not kp > 0:
        raise ConfigError(
            f"tau = {tau:g} s gives K_P = {gammas[0]:g} L0/tau - R = {kp:.4g} V/A <= 0: the CDM PI "
            f"would be slower than the coil itself (L0/R = {op.inductance / op.resistance:.4g} s); "
            f"choose tau < {gammas[0] * op.inductance / op.resistance:.4g} s",
            key="current_loop.tau",
        )
    small = c.small_time_constant or 1.0 / config.drive.pwm_frequency
    return CurrentLoopDesign(
        c.method, kp, kp / ki, c.applied_kp or kp, c.applied_tn or kp / ki, small, c.sample_time,
        tau=tau, cdm=cdm_info(tau, gammas, pi.target),
    )


def _pd_design(config: Config, op: OperatingPoint) -> GapLoopDesign:
    from levtune.pipeline.cdm_results import PDGains
    from levtune.synthesis.cdm import cdm_pd

    g = required(config.gap_loop, "gap_loop")
    tau = required(g.tau, "gap_loop.tau")
    gammas = configured_gammas(g, 3)
    pd = cdm_pd(op.mass, op.k_i, op.k_x, tau, gammas)
    gains = PDGains(float(pd.k_p), float(pd.k_d), float(pd.tau_d), float(pd.k_ref))
    return GapLoopDesign(
        g.method, None, g.sample_time, np.nan, "measurement", np.nan, np.nan,
        tau=tau, pd=gains, cdm=cdm_info(tau, gammas, pd.target),
    )


def _velocity(config: Config) -> str:
    return "observer" if config.observer is not None else "backward difference"


def _state_feedback_design(config: Config, op: OperatingPoint) -> tuple[GapLoopDesign, StateFeedbackDesign]:
    from levtune.pipeline.cdm_results import StateFeedbackDesign
    from levtune.synthesis.state_feedback import three_state_feedback

    g = required(config.gap_loop, "gap_loop")
    tau = required(g.tau, "gap_loop.tau")
    gammas = configured_gammas(g, 3)
    sf = three_state_feedback(op.mass, op.k_i, op.k_x, op.inductance, op.resistance, tau, gammas)
    gap = GapLoopDesign(g.method, None, g.sample_time, np.nan, "", np.nan, np.nan,
                            tau=tau, cdm=cdm_info(tau, gammas, sf.target))
    k = (float(sf.k1), float(sf.k2), float(sf.k3))
    return gap, StateFeedbackDesign(k, float(sf.k_ref), tau, g.sample_time, _velocity(config))


def _zero_power_design(config: Config, op: OperatingPoint) -> tuple[ZeroPowerDesign, CDMInfo]:
    from levtune.pipeline.cdm_results import ZeroPowerDesign
    from levtune.synthesis.state_feedback import zero_power_feedback

    z = required(config.zero_power, "zero_power")
    gammas = configured_gammas(z, 4)
    zp = zero_power_feedback(op.mass, op.k_i, op.k_x, op.inductance, op.resistance, z.tau, gammas,
                             k_e=z.ke)
    design = ZeroPowerDesign(
        z.method, (float(zp.k1), float(zp.k2), float(zp.k3)), float(zp.k_e), float(zp.k_e_formula),
        z.ke is not None, z.tau, op.gap, z.sample_time, _velocity(config),
    )
    return design, cdm_info(z.tau, gammas, zp.target)


def _observer_design(config: Config, op: OperatingPoint, dt: float) -> tuple[ObserverDesign, StateSpace, CDMInfo]:
    from levtune.pipeline.cdm_results import ObserverDesign
    from levtune.synthesis.observer import luenberger_observer

    o = required(config.observer, "observer")
    gammas = configured_gammas(o, 2)
    ob = luenberger_observer(op.mass, op.k_i, op.k_x, o.tau, gammas[0])
    block = ss(ob.a, ob.b, ob.c, ob.d, inputs=("obs.i", "obs.y"), outputs=("x_hat", "v_hat"))
    design = ObserverDesign(float(ob.l1), float(ob.l2), o.tau, ob.poles, dt, o.discretization)
    return design, block, cdm_info(o.tau, gammas, ob.target)


def _dob_parts(config: Config, op: OperatingPoint) -> tuple[DisturbanceObserver, StateSpace, CDMInfo]:
    from levtune.synthesis.observer import disturbance_observer

    d = required(config.dob, "dob")
    gammas = configured_gammas(d, 2)
    dob = disturbance_observer(op.mass, op.k_i, op.k_x, d.tau, gammas[0])
    block = ss(dob.a, dob.b, dob.c, dob.d, inputs=("dob.u", "dob.y"), outputs=("d_hat",))
    return dob, block, cdm_info(d.tau, gammas, dob.q_den)


# ---------------------------------------------------------------------------------------------
# Pipeline


@dataclass(frozen=True)
class DesignedParts:
    """Everything designed before the analysis (see ``_assemble``)."""

    kind: str
    op: OperatingPoint
    cur: CurrentLoopDesign | None
    gap: GapLoopDesign | None
    sf: StateFeedbackDesign | None
    zp: ZeroPowerDesign | None
    obs: ObserverDesign | None
    dob: DisturbanceObserver | None
    zc: ZeroCurrentDesign | None
    gains: cascade.CascadeGains | None
    cdm: dict[str, CDMInfo]
    loop: LoopParts


MAX_POLE_SAMPLES = 20.0
"""Largest p T of the open-loop unstable pole p [rad/s] and the outer loop's sample time T [s]
that levtune analyses: e^(p T) = 5e8, the gap grows 500 million-fold in one sample. A sampled
loop with one sample of delay loses that pole long before (about p T > 1)."""


def check_sample_time(config: Config, op: OperatingPoint) -> None:
    """The outer loop's sample time against the plant's own time scale, the unstable pole
    sqrt(-k_x/m) (ConfigError naming the sample time beyond MAX_POLE_SAMPLES)."""
    section = "gap_loop" if config.gap_loop is not None else "zero_power"
    loop = config.gap_loop if config.gap_loop is not None else config.zero_power
    pole = op.open_loop_pole
    if loop is None or not np.isfinite(pole) or pole * loop.sample_time <= MAX_POLE_SAMPLES:
        return
    raise ConfigError(
        f"{loop.sample_time:g} s is {pole * loop.sample_time:.3g} time constants of the actuator's "
        f"unstable pole ({pole:.4g} rad/s, sqrt(-k_x/m)): the gap grows e^{pole * loop.sample_time:.3g}-fold "
        f"within one sample, which no sampled loop can catch; choose a sample time well below "
        f"{1.0 / pole:.3g} s", key=f"{section}.sample_time")


@contextmanager
def float64_guard(config: Config) -> Iterator[None]:
    """What the config-boundary checks let through but float64 cannot carry (a bias current of
    1e-308 A makes k_i vanish and the gains infinite): one ConfigError naming the loop whose
    design or analysis failed, never a NumPy exception; float warnings silenced inside."""
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            yield
    except (np.linalg.LinAlgError, OverflowError, ZeroDivisionError) as exc:
        key = "gap_loop" if config.gap_loop is not None else "zero_power"
        raise ConfigError(
            f"the loop cannot be analysed in float64 ({exc}): the actuator's and the controller's "
            "values together are beyond what its matrices can carry; check their magnitudes and units",
            key=key) from None


def assemble(config: Config) -> DesignedParts:
    """Operating point, every loop's design and the LoopParts the models are built from
    (float64_guard: a design float64 cannot carry is a ConfigError)."""
    with float64_guard(config):
        return _assemble(config)


def _assemble(config: Config) -> DesignedParts:
    """assemble's stages."""
    kind = design_kind(config)
    check_structure(config, kind)
    op = operating_point(config)
    check_sample_time(config, op)
    cdm: dict[str, CDMInfo] = {}
    cur = gap = sf = zp = obs = None
    zc = _zero_current_design(config, op)
    gains = None
    if kind == "paper-cascade":
        cur = current_loop_design(config, op)
        gap = gap_loop_design(config, op)
        gains = cascade_gains(config, op, cur, gap)
        dt = gap.sample_time
    elif kind == "cdm-cascade":
        cur = current_loop_design(config, op)
        gap = _pd_design(config, op)
        gains = cascade_gains(config, op, cur, gap)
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
    loop = LoopParts(
        kind=kind, mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance,
        resistance=op.resistance, dt=dt, cascade=gains,
        pd=None if gap is None or gap.pd is None else (gap.pd.k_p, gap.pd.k_d, gap.pd.tau_d, gap.pd.k_ref),
        pd_method=config.gap_loop.discretization if config.gap_loop else "tustin",
        gain=sf.k if sf else (zp.k if zp else None), k_ref=sf.k_ref if sf else 0.0, ke=zp.ke if zp else None,
        # each part above is designed exactly when its section is given (zp: [zero_power])
        ke_method=config.zero_power.discretization if config.zero_power is not None else "tustin",
        observer=observer_block,
        observer_method=config.observer.discretization if config.observer is not None else "zoh",
        dob=dob_block, dob_method=config.dob.discretization if config.dob is not None else "tustin",
        zero_current_gain=zc.gain if zc else 0.0,
        zero_current_method=config.zero_current.discretization if config.zero_current is not None else "tustin",
        gap_delay=gap_delay_samples(config, dt), gap_age=gap_age_samples(config, dt, op),
    )
    return DesignedParts(kind, op, cur, gap, sf, zp, obs, dob, zc, gains, cdm, loop)


def dob_result(config: Config, parts: DesignedParts) -> DOBDesign | None:
    """The DOB's design with the as-run loop it is taken out of (its effect), or None."""
    dob = parts.dob
    if dob is None:
        return None
    from levtune.pipeline.cdm_results import DOBDesign

    section = required(config.dob, "dob")
    without = analyse(as_run_model(parts.loop.without("dob")))
    return DOBDesign(
        section.tau, tuple(map(float, dob.q_num)), tuple(map(float, dob.q_den)),
        tuple(map(float, dob.qinv_num)), tuple(map(float, dob.qinv_den)), dob.poles,
        q_bandwidth(dob.q_den), parts.loop.dt, section.discretization, without,
    )


def check_structure(config: Config, kind: str) -> None:
    """Observer / DOB sections on designs without what they need."""
    if (config.observer is not None and kind == "paper-cascade"
            and required(config.gap_loop, "gap_loop").derivative_on == "error"):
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


def current_loop_design(config: Config, op: OperatingPoint | None = None) -> CurrentLoopDesign:
    """Magnitude-optimum PI (paper 000 Eqs. 12, 14) or CDM PI (thesis Table 4.3, needs ``op``)
    and the gains actually applied; L0 from ``op`` when given, else actuator.coil.inductance."""
    c = required(config.current_loop, "current_loop")
    if c.method == "cdm":
        return cdm_current_loop_design(config, op if op is not None else operating_point(config))
    small = c.small_time_constant or 1.0 / config.drive.pwm_frequency
    inductance = (op.inductance if op is not None
                  else required(config.actuator.coil.inductance, "actuator.coil.inductance"))
    kp, tn = (float(v) for v in magnitude_optimum(inductance, config.actuator.coil.resistance, small))
    return CurrentLoopDesign(c.method, kp, tn, c.applied_kp or kp, c.applied_tn or tn, small, c.sample_time)


def gap_loop_design(config: Config, op: OperatingPoint) -> GapLoopDesign:
    """Oscillator PID of paper 000 Sec. 3.2; refuses K_c <= 2 (no real d in Eq. 32)."""
    g = required(config.gap_loop, "gap_loop")
    kc = required(g.kc, "gap_loop.kc")
    if kc <= 2.0:
        raise ConfigError(
            f"kc = {kc:g}: the damping constant d of Eq. 32 exists only for kc > 2 "
            "(c = kc k_x must be stiffer than 2 k_x); the paper uses 2.5 to 4.5",
            key="gap_loop.kc",
        )
    pid = oscillator_pid(op.mass, op.k_i, op.k_x, kc, g.tn_over_tv)
    pid = OscillatorPID(**{k: float(v) for k, v in vars(pid).items()})
    return GapLoopDesign(g.method, pid, g.sample_time, g.derivative_filter_n, g.derivative_on,
                         float(pd_double_pole(op.mass, pid.d)), float(pd_static_error(kc)))


def cascade_gains(config: Config, op: OperatingPoint, cur: CurrentLoopDesign,
                  gap: GapLoopDesign) -> cascade.CascadeGains:
    """The numbers the cascade models need, with the applied current gains. A CDM PD cascade
    has no oscillator PID: its PID fields are NaN (the PD gains are a part of LoopParts)."""
    nan = float("nan")
    k_pid, tn, tv = (gap.pid.k_pid, gap.pid.tn, gap.pid.tv) if gap.pid is not None else (nan, nan, nan)
    zc = config.zero_current.gain if config.zero_current else 0.0
    return cascade.CascadeGains(
        mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance, resistance=op.resistance,
        current_kp=cur.applied_kp, current_tn=cur.applied_tn, small_time_constant=cur.small_time_constant,
        k_pid=k_pid, tn=tn, tv=tv, filter_n=gap.derivative_filter_n,
        derivative_on=gap.derivative_on, zero_current_gain=zc,
        current_dt=cur.sample_time, gap_dt=gap.sample_time,
        current_method=required(config.current_loop, "current_loop").discretization,
        gap_method=required(config.gap_loop, "gap_loop").discretization,
        zero_current_method=config.zero_current.discretization if config.zero_current else "tustin",
    )


def _zero_current_design(config: Config, op: OperatingPoint) -> ZeroCurrentDesign | None:
    if config.zero_current is None:
        return None
    low, high = config.actuator.gap_range
    if not low <= op.zero_current_gap <= high:
        where = "not even at" if op.zero_current_gap < low else "already beyond"
        raise ConfigError(
            f"the magnets alone hold the weight ({op.weight:.3g} N) {where} the gap limit: zero-current "
            f"gap {op.zero_current_gap * 1e3:.3g} mm lies outside gap_range [{low * 1e3:g}, {high * 1e3:g}] mm, "
            "so a zero-current loop has nowhere to settle; remove [zero_current] or change the magnets/mass"
            + mass_hint(config, lambda weight: zero_current_gap(config, weight)),
            key="zero_current",
        )
    gain = config.zero_current.gain
    return ZeroCurrentDesign(gain, float(zero_current_pole(gain, op.k_i, op.k_x)))
