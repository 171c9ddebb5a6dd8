"""The design pipeline: Config -> operating point -> the parts' designs -> the assembled loop in
its three models -> analysis and verdicts.

Pure: no file access, no printing. User mistakes that only the design reveals (a gain that
cannot be stable as run, a zero-current loop with nowhere to settle) raise ConfigError; marginal
but valid designs collect warnings. Every design kind runs the same stages: ``parts.assemble``
designs every part the config has and assembles the loop (``loop.assembly``), ``loop.analysis``
analyses its models, ``verdicts`` judges them (one refusal for an unstable current loop, of any
method); the oscillator-PID cascade adds its K_c figures.
"""

from __future__ import annotations

import numpy as np

from levtune.config import Config
from levtune.errors import UnstableDesignError
from levtune.loop import assembly, cascade
from levtune.loop.analysis import analyse
from levtune.pipeline import defaults, headroom, verdicts
from levtune.pipeline.noise import delay_clause, noise_result, sensor_notes
from levtune.pipeline.parts import assemble, dob_result, float64_guard
from levtune.pipeline.results import Design
from levtune.synthesis.oscillator_pid import eq40_stability_limit


def design(config: Config, *, reference_models: bool = True, allow_unstable: bool = False) -> Design:
    """Run the whole pipeline on a validated config, for every design kind.

    reference_models=False skips the idealised models (a) and (b), which are shown beside the
    as-run model but decide nothing (closed_loop_paper, closed_loop_continuous are then None and
    kc_stability_interval_continuous NaN); ``levtune check`` uses it. allow_unstable=True
    (``export-header --force``, every design kind) returns an as-run unstable design with the
    refusal as a warning instead of raising UnstableDesignError.
    """
    with float64_guard(config):
        return _design(config, reference_models=reference_models, allow_unstable=allow_unstable)


def _design(config: Config, *, reference_models: bool, allow_unstable: bool) -> Design:
    """The stages of ``design``: the parts designed and assembled, the checks of the operating
    point and of the thesis's rules, the current loop of a cascade on its own, the loop as run,
    the idealised models beside it, and the oscillator-PID cascade's K_c figures."""
    parts = assemble(config)
    kind, op, cur, gap, zp, gains, loop = parts.kind, parts.op, parts.cur, parts.gap, parts.zp, parts.gains, parts.loop
    warnings = list(verdicts.operating_point_checks(config, op))
    warnings += verdicts.sensor_range_warnings(config, op)
    notes = list(verdicts.operating_point_notes(config, op, kind))
    warnings += verdicts.rule_warnings(config, parts)

    # The current loop of a cascade first: when it is unstable on its own, it (not the gap
    # loop) is to blame.
    current_analysis, bandwidth = None, np.nan
    step_applied = step_computed = None
    if gains is not None and cur is not None:  # the cascades have both, the other kinds neither
        current_analysis, bandwidth = cascade.current_loop_analysis(gains)
        if not current_analysis.stable:
            message = verdicts.current_unstable_message(config, cur, current_analysis)
            if not allow_unstable:
                raise UnstableDesignError(message, key=verdicts.current_key(config))
            warnings.append(f"UNSTABLE as run: {message}")
        else:
            warnings += verdicts.current_damping_warning(config, cur, current_analysis)
        step_applied = cascade.current_step(gains, cur.applied_kp, cur.applied_tn)
        step_computed = cascade.current_step(gains, cur.kp, cur.tn)
    as_run = analyse(assembly.as_run_model(loop))
    if not as_run.stable:
        key, message = verdicts.unstable_reason(config, parts, as_run)
        message += delay_clause(config, loop)
        if not allow_unstable:
            raise UnstableDesignError(message, key=key)
        warnings.append(f"UNSTABLE as run: {message}")
    ideal = analyse(assembly.ideal_model(loop)) if reference_models else None
    continuous = analyse(assembly.continuous_model(loop)) if reference_models else None
    ideal_name = "idealised paper model" if kind == "paper-cascade" else "idealised CDM design model"
    marginal = defaults.marginal_warning(as_run, ideal, ideal_name)
    if marginal:
        warnings.append(marginal)
    zc = parts.zc
    voltage = headroom.voltage_headroom(config, loop, op, as_run, zc.pole_estimate if zc is not None else None)
    warnings += filter(None, [headroom.headroom_warning(voltage)])
    notes += verdicts.observer_notes(config, kind)
    if config.schedule is not None:
        notes.append("this is the design at the config's own gap; the MCU runs the [schedule] over the gap "
                     "(levtune schedule analyses it, export-header writes it)")
    notes += sensor_notes(config, loop)
    if zp is not None and zp.ke_override:
        notes.append(f"zero_power.ke = {zp.ke:g} V/(A s) applied (override); the Sec. 5.3 formula "
                     f"gives {zp.ke_formula:.4g} (ERRATA 001-4); k1, k2, k3 stay the CDM design")
    excitation = None
    if config.excitation is not None and as_run.stable:
        from levtune.pipeline.excitation import predict

        excitation = predict(config, loop, op, as_run.poles)
        warnings += excitation.warnings() if excitation is not None else []
    limit, interval, interval_continuous = _kc_figures(config, parts, as_run, continuous)
    return Design(
        config=config, operating_point=op, current_loop=cur, gap_loop=gap, zero_current=parts.zc,
        closed_loop=as_run, closed_loop_paper=ideal, closed_loop_continuous=continuous,
        current_loop_analysis=current_analysis, current_loop_bandwidth=bandwidth,
        current_step_applied=step_applied, current_step_computed=step_computed,
        kc_stability_limit=limit, kc_stability_interval=interval,
        kc_stability_interval_continuous=interval_continuous,
        gains=gains if kind == "paper-cascade" else None, warnings=tuple(warnings), kind=kind,
        state_feedback=parts.sf, zero_power=zp, observer=parts.obs, dob=dob_result(config, parts),
        cdm=parts.cdm, notes=tuple(notes), loop_parts=loop, noise=noise_result(config, loop, op),
        voltage=voltage, excitation=excitation,
    )


def _kc_figures(config: Config, parts, as_run, continuous) -> tuple[float, tuple[float, float], tuple[float, float]]:
    """The oscillator-PID cascade's K_c stability limit of corrected Eq. (40) and the K_c
    intervals stable as run and in the continuous model (T_N, T_V held); NaN for the other
    kinds, whose gap controllers have no K_c."""
    nan2 = (float("nan"), float("nan"))
    gap, op = parts.gap, parts.op
    if parts.kind != "paper-cascade" or gap is None or gap.pid is None:
        return float("nan"), nan2, nan2
    return (float(eq40_stability_limit(op.mass, op.k_x, gap.pid.tn, gap.pid.tv)),
            verdicts.kc_stability_interval(config, parts, as_run),
            verdicts.kc_stability_interval(config, parts, continuous, discrete=False) if continuous else nan2)
