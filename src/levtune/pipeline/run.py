"""The design pipeline: Config -> operating point -> loop designs -> closed-loop analyses.

Pure: no file access, no printing. User mistakes that only the design reveals (a gain that
cannot be stable as run, a zero-current loop with nowhere to settle) raise ConfigError; marginal
but valid designs collect warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from levtune.loop import cascade
from levtune.plant import hybrid as plant
from levtune.config import Config
from levtune.synthesis.magnitude_optimum import magnitude_optimum
from levtune.errors import ConfigError, UnstableDesignError
from levtune.synthesis.oscillator_pid import OscillatorPID, eq40_stability_limit, oscillator_pid, pd_double_pole, pd_static_error
from levtune.loop.analysis import LoopAnalysis, analyse, stable_at, stable_intervals
from levtune.synthesis.zero_current import zero_current_pole

EQUILIBRIUM_TOLERANCE = 0.01
"""Relative force imbalance |F(I_0, x0) - m g| / (m g) above which the operating point is not
called an equilibrium."""

MARGINAL_PHASE_MARGIN = 30.0
MARGINAL_PEAK_SENSITIVITY = 2.0


@dataclass(frozen=True)
class OperatingPoint:
    """Linearisation point and its coefficients (SI). zero_current_gap is NaN without magnets."""

    gap: float
    bias_current: float
    holding_current: float
    force: float
    weight: float
    k_i: float
    k_x: float
    inductance: float
    resistance: float
    mass: float
    open_loop_pole: float
    zero_current_gap: float
    circuit_inductance: float
    model: str = "hybrid-circuit"
    configured_gap: float = float("nan")
    bias_source: str = "configured"
    magnet_current: float = float("nan")
    """model: actuator.model; configured_gap: actuator.gap (differs from ``gap`` where a zero-power
    loop settles elsewhere); bias_source: "configured", "force balance" (solved, bias omitted),
    "zero power" or "not given"; magnet_current: i_m of the thesis models [A] (NaN: not used)."""

    @property
    def is_equilibrium(self) -> bool:
        return abs(self.force - self.weight) <= EQUILIBRIUM_TOLERANCE * self.weight


@dataclass(frozen=True)
class CurrentLoopDesign:
    """Current PI: computed kp [Ohm], tn [s]; applied_* are what the MCU runs."""

    method: str
    kp: float
    tn: float
    applied_kp: float
    applied_tn: float
    small_time_constant: float
    sample_time: float
    tau: float = float("nan")
    cdm: Any = None
    """tau: tau_c of a CDM PI [s] (NaN otherwise); cdm: its thesis.CDMInfo."""

    @property
    def ki(self) -> float:
        return self.kp / self.tn

    @property
    def applied_ki(self) -> float:
        return self.applied_kp / self.applied_tn


@dataclass(frozen=True)
class GapLoopDesign:
    """Air-gap PID and its idealised PD figures (ERRATA 000-4, 000-5); for the thesis methods
    pid is None and those figures NaN, tau is the CDM time constant [s], pd the CDM PD gains
    (thesis.PDGains, method "cdm-pd") and cdm the thesis.CDMInfo."""

    method: str
    pid: OscillatorPID | None
    sample_time: float
    derivative_filter_n: float
    derivative_on: str
    pd_double_pole: float
    pd_static_error: float
    tau: float = float("nan")
    pd: Any = None
    cdm: Any = None


@dataclass(frozen=True)
class ZeroCurrentDesign:
    """Zero-current integrator K_r [m/(A s)] and the slow pole it adds (closed-form estimate)."""

    gain: float
    pole_estimate: float


@dataclass(frozen=True)
class Design:
    """A complete design with its three closed-loop analyses; ``closed_loop`` (as run) decides."""

    config: Config
    operating_point: OperatingPoint
    current_loop: CurrentLoopDesign
    gap_loop: GapLoopDesign
    zero_current: ZeroCurrentDesign | None
    closed_loop: LoopAnalysis
    closed_loop_paper: LoopAnalysis | None
    closed_loop_continuous: LoopAnalysis | None
    current_loop_analysis: LoopAnalysis
    current_loop_bandwidth: float
    current_step_applied: cascade.CurrentStep
    current_step_computed: cascade.CurrentStep
    kc_stability_limit: float
    kc_stability_interval: tuple[float, float]
    kc_stability_interval_continuous: tuple[float, float]
    gains: cascade.CascadeGains | None
    warnings: tuple[str, ...] = field(default=())
    kind: str = "paper-cascade"
    state_feedback: Any = None
    zero_power: Any = None
    observer: Any = None
    dob: Any = None
    cdm: dict = field(default_factory=dict)
    notes: tuple[str, ...] = field(default=())
    thesis_loop: Any = None
    """kind: "paper-cascade" (paper 000), or thesis 001's "cdm-cascade", "state-feedback",
    "zero-power" (levtune.pipeline.parts): for those, gains is None, the kc fields NaN, closed_loop_paper
    the idealised CDM design model, current_loop* None where there is no current loop, and
    state_feedback, zero_power, observer, dob, cdm ({loop: CDMInfo}) hold the thesis designs.
    notes: facts worth printing that are not warnings (a solved bias current, a settling gap).
    thesis_loop: the thesis_loops.ThesisLoop the models were built from (the thesis kinds'
    counterpart of gains: thesis_loops.as_run_model(d.thesis_loop) is the analysed loop)."""


def operating_point(config: Config) -> OperatingPoint:
    """Linearise the configured actuator at its design gap and bias current (thesis models and
    zero-power loops: levtune.pipeline.parts.operating_point)."""
    if config.actuator.model != "hybrid-circuit" or config.zero_power is not None:
        from levtune.pipeline import parts as thesis

        return thesis.operating_point(config)
    a = config.actuator
    weight = a.mass * config.environment.gravity
    circuit = hybrid_circuit(config)
    bias = 0.0 if a.bias_current is None else a.bias_current
    k_x = float(plant.hybrid_k_x(circuit, bias, a.gap))
    return OperatingPoint(
        gap=a.gap, bias_current=bias,
        holding_current=float(plant.hybrid_holding_current(circuit, weight, a.gap)),
        force=float(plant.hybrid_force(circuit, bias, a.gap)), weight=weight,
        k_i=float(plant.hybrid_k_i(circuit, bias, a.gap)), k_x=k_x,
        inductance=a.coil.inductance, resistance=a.coil.resistance, mass=a.mass,
        open_loop_pole=float(plant.open_loop_pole(a.mass, k_x)),
        zero_current_gap=float(plant.hybrid_zero_current_gap(circuit, weight)),
        circuit_inductance=float(plant.hybrid_coil_inductance(circuit, a.gap)),
    )


def hybrid_circuit(config: Config) -> plant.HybridCircuit:
    """The magnetic circuit of a "hybrid-circuit" actuator."""
    m, coil = config.actuator.magnet, config.actuator.coil
    return plant.HybridCircuit(m.remanence, m.relative_permeability, m.thickness, m.area, coil.turns)


def current_loop_design(config: Config, op: OperatingPoint | None = None) -> CurrentLoopDesign:
    """Magnitude-optimum PI (paper 000 Eqs. 12, 14) or CDM PI (thesis Table 4.3, needs ``op``)
    and the gains actually applied; L0 from ``op`` when given, else actuator.coil.inductance."""
    c = config.current_loop
    if c.method == "cdm":
        from levtune.pipeline import parts as thesis

        return thesis.cdm_current_loop_design(config, op if op is not None else operating_point(config))
    small = c.small_time_constant or 1.0 / config.drive.pwm_frequency
    inductance = op.inductance if op is not None else config.actuator.coil.inductance
    kp, tn = (float(v) for v in magnitude_optimum(inductance, config.actuator.coil.resistance, small))
    return CurrentLoopDesign(c.method, kp, tn, c.applied_kp or kp, c.applied_tn or tn, small, c.sample_time)


def gap_loop_design(config: Config, op: OperatingPoint) -> GapLoopDesign:
    """Oscillator PID of paper 000 Sec. 3.2; refuses K_c <= 2 (no real d in Eq. 32)."""
    g = config.gap_loop
    if g.kc <= 2.0:
        raise ConfigError(
            f"kc = {g.kc:g}: the damping constant d of Eq. 32 exists only for kc > 2 "
            "(c = kc k_x must be stiffer than 2 k_x); the paper uses 2.5 to 4.5",
            key="gap_loop.kc",
        )
    pid = oscillator_pid(op.mass, op.k_i, op.k_x, g.kc, g.tn_over_tv)
    pid = OscillatorPID(**{k: float(v) for k, v in vars(pid).items()})
    return GapLoopDesign(g.method, pid, g.sample_time, g.derivative_filter_n, g.derivative_on,
                         float(pd_double_pole(op.mass, pid.d)), float(pd_static_error(g.kc)))


def cascade_gains(config: Config, op: OperatingPoint, cur: CurrentLoopDesign, gap: GapLoopDesign):
    """The numbers the cascade models need, with the applied current gains."""
    zc = config.zero_current.gain if config.zero_current else 0.0
    return cascade.CascadeGains(
        mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance, resistance=op.resistance,
        current_kp=cur.applied_kp, current_tn=cur.applied_tn, small_time_constant=cur.small_time_constant,
        k_pid=gap.pid.k_pid, tn=gap.pid.tn, tv=gap.pid.tv, filter_n=gap.derivative_filter_n,
        derivative_on=gap.derivative_on, zero_current_gain=zc,
        current_dt=cur.sample_time, gap_dt=gap.sample_time,
        current_method=config.current_loop.discretization, gap_method=config.gap_loop.discretization,
        zero_current_method=config.zero_current.discretization if config.zero_current else "tustin",
    )


def kc_interval(kc: float, gains: tuple[float, float]) -> tuple[float, float]:
    """K_c interval from a loop-gain interval with T_N, T_V held: K_PID is proportional to
    (K_c - 1) (Eq. 38 with c = K_c k_delta), so K_c = 1 + (K_c,design - 1) k."""
    return (1.0 + (kc - 1.0) * gains[0], 1.0 + (kc - 1.0) * gains[1])


def design(config: Config, *, reference_models: bool = True, allow_unstable: bool = False) -> Design:
    """Run the whole pipeline on a validated config.

    reference_models=False skips the idealised models (a) paper and (b) continuous, which are
    shown beside the as-run model but decide nothing (closed_loop_paper, closed_loop_continuous
    are then None and kc_stability_interval_continuous NaN); ``levtune check`` uses it.
    allow_unstable=True (``export-header --force``, every design kind) returns an as-run
    unstable design with the refusal as a warning instead of raising UnstableDesignError.
    """
    if config.gap_loop is None or config.gap_loop.method != "oscillator-pid":
        from levtune.pipeline import parts as thesis

        return thesis.design(config, reference_models=reference_models, allow_unstable=allow_unstable)
    from levtune.pipeline import parts as thesis
    from levtune.loop import assembly as thesis_loops

    parts = thesis.assemble(config)
    op, cur, gap, zc, gains, loop = parts.op, parts.cur, parts.gap, parts.zc, parts.gains, parts.loop
    warnings = list(_operating_point_checks(config, op))
    warnings += thesis.rule_warnings(config, parts)
    paper = analyse(thesis_loops.ideal_model(loop)) if reference_models else None
    continuous = analyse(thesis_loops.continuous_model(loop)) if reference_models else None
    # The current loop first: when it is unstable on its own, it (not kc) is to blame.
    current_analysis, bandwidth = cascade.current_loop_analysis(gains)
    if not current_analysis.stable:
        if cur.method == "cdm":
            error = UnstableDesignError(thesis.current_unstable_message(config, cur, current_analysis),
                                        key=thesis.current_key(config))
        else:
            error = UnstableDesignError(
                f"the discrete current loop (kp {cur.applied_kp:.4g} Ohm, tn {cur.applied_tn:.4g} s at "
                f"{cur.sample_time:g} s with one sample of delay) is unstable; lower applied_kp",
                key="current_loop.applied_kp" if config.current_loop.applied_kp else "current_loop",
            )
        if not allow_unstable:
            raise error
        warnings.append(f"UNSTABLE as run: {error.message}")
    as_run = analyse(thesis_loops.as_run_model(loop))
    if not as_run.stable:
        key, message = _unstable_reason(config, parts, as_run)
        if not allow_unstable:
            raise UnstableDesignError(message, key=key)
        warnings.append(f"UNSTABLE as run: {message}")
    message = marginal_warning(as_run, paper, "idealised paper model")
    if message:
        warnings.append(message)
    notes = list(_observer_notes(config))
    return Design(
        config=config, operating_point=op, current_loop=cur, gap_loop=gap, zero_current=zc,
        closed_loop=as_run, closed_loop_paper=paper, closed_loop_continuous=continuous,
        current_loop_analysis=current_analysis, current_loop_bandwidth=bandwidth,
        current_step_applied=cascade.current_step(gains, cur.applied_kp, cur.applied_tn),
        current_step_computed=cascade.current_step(gains, cur.kp, cur.tn),
        kc_stability_limit=float(eq40_stability_limit(op.mass, op.k_x, gap.pid.tn, gap.pid.tv)),
        kc_stability_interval=_kc_stability_interval(config, parts, as_run),
        kc_stability_interval_continuous=(_kc_stability_interval(config, parts, continuous, discrete=False)
                                          if continuous else (float("nan"), float("nan"))),
        gains=gains, warnings=tuple(warnings), observer=parts.obs, dob=thesis.dob_result(config, parts),
        cdm=parts.cdm, notes=tuple(notes), thesis_loop=loop,
    )


def _observer_notes(config: Config):
    if config.observer is not None:
        yield ("the oscillator PID's derivative path reads the observer's velocity estimate "
               "(P and I act on the measured gap; gap_loop.derivative_filter_n is not used)")


def _kc_stability_interval(config: Config, parts, analysis: LoopAnalysis,
                           discrete: bool = True) -> tuple[float, float]:
    """The K_c interval (T_N, T_V held) over which the loop is stable. Scaling K_PID scales the
    loop gain at the break unless a DOB reads the applied command, so the loop-gain interval
    serves (``kc_interval``) without a DOB; with one, K_PID itself is scaled and bisected."""
    kc = config.gap_loop.kc
    if parts.loop.dob is None:
        return kc_interval(kc, analysis.gain_interval)
    if not analysis.stable:
        return (float("nan"), float("nan"))
    from levtune.loop import assembly as thesis_loops

    model = thesis_loops.as_run_model if discrete else thesis_loops.continuous_model

    def stable(k: float) -> bool:
        trial = replace(parts.loop, cascade=replace(parts.gains, k_pid=parts.gains.k_pid * float(k)))
        return bool(stable_at(model(trial), [1.0])[0])

    grid = np.geomspace(1e-3, 1e3, 61)
    found = [iv for iv in stable_intervals(stable, grid, rel=1e-6) if iv[0] <= 1.0 <= iv[1]]
    if not found:
        return (float("nan"), float("nan"))
    return kc_interval(kc, found[0])


def _unstable_reason(config: Config, parts, as_run: LoopAnalysis) -> tuple[str, str]:
    """(key, message) of an as-run instability: the DOB or observer when the loop is stable
    without it, else the retuned K_c ranges that would be stable."""
    from levtune.pipeline import parts as thesis

    loop = parts.loop
    for name, key in (("dob", "dob.tau"), ("observer", "observer.tau")):
        if getattr(loop, name) is not None and thesis.stable_loop(loop.without(name)):
            return key, thesis.unstable_message(config, "paper-cascade", loop, as_run, key)
    return "gap_loop.kc", _unstable_message(config, parts.gains, parts.op, loop)


def marginal_warning(as_run: LoopAnalysis, ideal: LoopAnalysis | None = None,
                     ideal_name: str = "idealised paper model") -> str | None:
    """The "marginal as run" warning (PM < 30 deg or Ms > 2 as run), or None."""
    if not (as_run.phase_margin_deg < MARGINAL_PHASE_MARGIN
            or as_run.peak_sensitivity > MARGINAL_PEAK_SENSITIVITY):
        return None
    return (
        f"marginal as run: phase margin {as_run.phase_margin_deg:.1f} deg (want >= "
        f"{MARGINAL_PHASE_MARGIN:g}), peak sensitivity Ms {as_run.peak_sensitivity:.2f} (want <= "
        f"{MARGINAL_PEAK_SENSITIVITY:g})"
        + (f"; the {ideal_name} shows {ideal.phase_margin_deg:.1f} deg" if ideal else "")
    )


def _operating_point_checks(config: Config, op: OperatingPoint):
    low, high = config.drive.current_limits
    if np.isfinite(op.bias_current) and not low <= op.bias_current <= high:
        raise ConfigError(
            f"bias current {op.bias_current:g} A lies outside drive.current_limits [{low:g}, {high:g}] A",
            key="actuator.bias_current",
        )
    if np.isfinite(op.force) and not op.is_equilibrium:
        yield (
            f"bias current {op.bias_current:g} A is not an equilibrium at gap {op.gap * 1e3:g} mm: "
            f"force {op.force:.2f} N vs weight {op.weight:.2f} N (holding current "
            f"{op.holding_current:.3g} A); linearised there anyway"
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
            "so a zero-current loop has nowhere to settle; remove [zero_current] or change the magnets/mass",
            key="zero_current",
        )
    gain = config.zero_current.gain
    return ZeroCurrentDesign(gain, float(zero_current_pole(gain, op.k_i, op.k_x)))


def _unstable_message(config: Config, gains: cascade.CascadeGains, op: OperatingPoint, loop=None) -> str:
    kc = config.gap_loop.kc
    timing = (f"the sampled loop (gap {config.gap_loop.sample_time:g} s, current "
              f"{config.current_loop.sample_time:g} s, one sample of delay each)")
    intervals = retuned_kc_intervals(config, gains, op, loop=loop)
    if not intervals:
        return (f"{timing} is unstable at kc = {kc:g} and at every kc from 2 to 100 (T_V, T_N retuned); "
                "shorten the sample times or lower the current-loop gains")
    shown = " or ".join(f"{lo:.3g} < kc < {hi:.3g}" for lo, hi in intervals)
    return f"{timing} is unstable at kc = {kc:g}; designs with {shown} are stable as run (T_V, T_N retuned)"


def retuned_kc_intervals(config: Config, gains: cascade.CascadeGains, op: OperatingPoint,
                         kc_range=(2.0, 100.0), points=60, loop=None) -> list[tuple[float, float]]:
    """K_c intervals whose full redesign (T_V, T_N retuned, Eqs. 28, 32) is stable as run,
    from a log scan refined by bisection to 3 significant digits (error-path only). ``loop``:
    the assembled thesis_loops.ThesisLoop (with its observer and DOB); None: the PID alone."""
    from levtune.loop import assembly as thesis_loops

    if loop is None:
        loop = thesis_loops.paper_loop(gains)

    def stable(kc: float) -> bool:
        pid = oscillator_pid(op.mass, op.k_i, op.k_x, kc, config.gap_loop.tn_over_tv)
        trial = replace(gains, k_pid=float(pid.k_pid), tn=float(pid.tn), tv=float(pid.tv))
        return bool(stable_at(thesis_loops.as_run_model(replace(loop, cascade=trial)), [1.0])[0])

    grid = kc_range[0] + np.geomspace(1e-3, kc_range[1] - kc_range[0], points)
    return stable_intervals(stable, grid, rel=1e-4)
