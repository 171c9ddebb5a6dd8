"""``levtune export-header``: one self-contained C99 header per design and target.

The step functions print :func:`levtune.firmware.reference.plan` of each :class:`~levtune.firmware.reference.Block`
(the analysed discrete matrices, rounded once to float32), so the header runs exactly the
difference equations levtune analysed and ``levtune trace`` evaluates. Adding a block type (state
feedback, observer, DOB) needs a Block builder in ``reference``; :func:`block_c` emits any of
them. Targets add vendor formats (``levtune.firmware.vendor``): CMSIS-DSP arm_pid and the PWM timer for
stm32, TI DCL initialisers for c2000. ``--fixed q15|q31`` replaces the float step functions by
integer ones (``levtune.firmware.fixedpoint``).

Everything that reaches the text from the config passes :func:`comment_text` or
:func:`c_identifier`; nothing depends on the clock, so the same input gives the same bytes.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware import controllers
from levtune.firmware.c_writer import (
    Writer,
    block_c,
    c_float,
    c_identifier,
    comment_text,
    margins_text,
)
from levtune.firmware.settings import (
    FIXED_FORMATS,
    TARGETS,
    Settings,
    check_prefix,
    options_text,
    settings_for,
)
from levtune.firmware.targets import c2000_section, duty_section, sensor_section, stm32_section, vendor_dcl_version


@dataclass(frozen=True)
class Header:
    """The header text and the warnings the CLI prints (also written into the header)."""

    text: str
    warnings: tuple[str, ...] = field(default=())


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def config_sha256(config) -> str:
    """SHA-256 of the parsed, validated config (config.Config): its values in SI units as
    canonical JSON (keys sorted, a key at its default left out, floats as their shortest exact
    decimal). Comments, layout, key order, a unit's spelling ("389 uH" or 389e-6) and a key
    written at its default do not change it; any value does."""
    import json

    from levtune.config import dump

    values = dump(config, mode="json", exclude_defaults=True)
    canonical = json.dumps(values, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return sha256(canonical.encode("utf-8"))


def header_filename(config, source) -> str:
    """The header's path relative to the config's folder: [export] file, else <config stem>.h."""
    from pathlib import Path

    if config.export is not None and config.export.file:
        return config.export.file
    return Path(source).stem + ".h"


def design_for_export(config, force: bool = False):
    """The design to export; an as-run unstable design only with ``force`` (then its warnings
    say so)."""
    from levtune.errors import UnstableDesignError
    from levtune.pipeline.run import design

    try:
        return design(config, reference_models=False)
    except UnstableDesignError as exc:
        if not force:
            raise ConfigError(f"{exc.message}; levtune refuses to export an unstable loop (--force "
                              "writes it anyway, with a warning in the header)", file=exc.file,
                              key=exc.key) from None
        return design(config, reference_models=False, allow_unstable=True)


def refusal_message(failing: tuple[tuple[str, str], ...]) -> str:
    """Why a design that fails its requirements (``render``'s ``failing``) is not exported."""
    shown = "; ".join(f"{key}: {finding}" for key, finding in failing)
    return (f"the design fails {'its requirement' if len(failing) == 1 else f'{len(failing)} requirements'} "
            f"({shown}); levtune refuses to export it (--force writes it anyway, recorded in the header)")


def write_header(path, text: str) -> bool:
    """Write ``text`` atomically unless ``path`` already holds exactly it (its timestamp then
    stays, so make does not rebuild); returns whether the file was written."""
    from pathlib import Path

    from levtune.files import write_atomic

    path = Path(path)
    try:
        if path.is_file() and path.read_bytes() == text.encode("utf-8"):
            return False
    except OSError:
        pass
    write_atomic(path, text)
    return True


def render_header(config, source, settings: Settings | None = None) -> str:
    """What ``levtune export-header SOURCE`` writes with the config's [export] settings (used by
    ``levtune check --headers``)."""
    from pathlib import Path

    source = Path(source)
    settings = settings or settings_for(config)
    d = design_for_export(config, settings.force)
    return render(d, config_name=source.name, settings=settings).text


# ---------------------------------------------------------------------------------------------
# Text assembly


def _period(dt: float) -> str:
    return f"{dt * 1e6:g} us" if dt < 1e-3 else f"{dt * 1e3:g} ms"


def _timing(design, blocks, p: str) -> str:
    """The calling sequence the analysis assumed, as text."""
    cfg = design.config
    lines = ["Timing the analysis assumed (one sample of computation delay per loop):"]
    if "current" in blocks:
        cur, gap = blocks["current"], blocks["gap"]
        lines += [f"  every {_period(cur.dt)}:  v = {p}current_step(&cs, i_cmd, i_meas);",
                  f"                duty = {p}duty_from_voltage(v);   -> applied at the next sample",
                  f"  every {_period(gap.dt)} ({cfg.oversampling} current sample{'s' if cfg.oversampling > 1 else ''}):"]
        if "observer" in blocks:
            lines.append(f"                {p}observer_step(&os, i_meas, gap_meas, est);  (est: gap, velocity)")
        ref = "gap_ref"
        if "zero_current" in blocks:
            lines.append(f"                corr = {p}zero_current_step(&zs, i_meas);")
            ref = "gap_ref + corr"
        meas = "est[0], est[1]" if "observer" in blocks else "gap_meas"
        lines.append(f"                i_ref = {p}gap_step(&gs, {ref}, {meas});")
        if "dob" in blocks:
            lines.append(f"                i_next = {p}dob_step(&ds, i_ref, i_cmd, gap_meas);  (i_cmd: applied now)")
            lines.append("                -> i_next becomes i_cmd at the next gap sample")
        else:
            lines.append("                -> becomes i_cmd at the next gap sample")
    else:
        sf = blocks["state_feedback"]
        lines.append(f"  every {_period(sf.dt)}:")
        if "observer" in blocks:
            lines.append(f"                {p}observer_step(&os, i_meas, gap_meas, est);  (est: gap, velocity)")
        args = ", ".join({"gap_est": "est[0]", "vel_est": "est[1]"}.get(a, a) for a in sf.arg_names)
        lines += [f"                v = {p}state_feedback_step(&ss, {args});",
                  f"                duty = {p}duty_from_voltage(v);   -> applied at the next sample"]
    return "\n".join(lines)


def render(design, *, config_name: str, settings: Settings, version: str | None = None,
           failing: tuple[tuple[str, str], ...] = ()) -> Header:
    """The header for ``design`` (see module docstring). ``config_name``: the config file's name;
    with the hash of design.config (``config_sha256``) it records where the header came from.
    ``failing``: the requirements the design fails, as (key, finding) pairs (``levtune check``'s;
    the command layer evaluates them). An as-run unstable design or a failing requirement is
    refused (ConfigError) unless ``settings.force``; a forced header records why, and --force on
    its options line. Raises ConfigError on a refusal."""
    from levtune.version import __version__

    s = settings
    if s.target not in TARGETS:
        raise ConfigError(f"unknown target {s.target!r}; valid: {', '.join(TARGETS)}", key="--target")
    if s.fixed is not None and s.fixed not in FIXED_FORMATS:
        raise ConfigError(f"unknown fixed-point format {s.fixed!r}; valid: {', '.join(FIXED_FORMATS)}",
                          key="--fixed")
    check_prefix(s.prefix)
    warnings = list(design.warnings)
    current_analysis = design.current_loop_analysis
    forced = False
    if not design.closed_loop.stable or (current_analysis is not None and not current_analysis.stable):
        if not s.force:
            raise ConfigError("the discrete closed loop as run is unstable; levtune refuses to export it "
                              "(--force writes it anyway, with a warning in the header)")
        warnings.append("FORCED EXPORT: the discrete closed loop as run is UNSTABLE; do not run this")
        forced = True
    if failing:
        if not s.force:
            raise ConfigError(refusal_message(failing), key=failing[0][0])
        warnings += [f"FORCED EXPORT: fails {key}: {finding}" for key, finding in failing]
        forced = True
    blocks = controllers.blocks(design)
    cfg = design.config
    w = Writer(s.prefix)
    up = w.up
    guard = f"{up}{c_identifier(config_name.rsplit('.', 1)[0]).upper()}_H"
    target_notes = {
        "generic": "plain C99 structs and step functions",
        "stm32": "plus CMSIS-DSP arm_pid coefficients and the centre-aligned PWM timer",
        "c2000": f"plus {vendor_dcl_version()} DCL_PI / DCL_PID initialisers (sign-normalised)",
    }
    fmt = "float32" if s.fixed is None else f"fixed point {s.fixed}"
    analysis = [f"As run (model (c), {comment_text(design.kind)} design): {margins_text(design.closed_loop)}."]
    if current_analysis is not None:
        analysis.append(f"Current loop alone: {margins_text(current_analysis)};\n"
                        f"bandwidth {design.current_loop_bandwidth / (2 * np.pi):.4g} Hz.")
    w.comment(
        f"{comment_text(config_name)}: controller header generated by levtune {comment_text(version or __version__)}",
        f"config     {comment_text(config_name)}",
        f"sha256     {config_sha256(cfg)} (of the config's values)",
        f"actuator   {comment_text(cfg.actuator.name)}",
        f"target     {s.target} ({target_notes[s.target]}),\n           {fmt}, prefix {s.prefix}",
        f"options    {options_text(s, forced)}",
        "",
        "Do not edit: regenerate with `levtune export-header` and the options above (`levtune check\n"
        "--headers` does). The same config and options give the same bytes.",
        "",
        "What this is: the discrete controllers levtune analysed (model (c), as run), with the\n"
        "discrete coefficients rounded once to float32. `levtune trace` runs the same difference\n"
        "equations in Python; compiled with -std=c99 (or -ffp-contract=off), which keeps the\n"
        "compiler from fusing multiply-adds, they agree with it bit for bit.",
        "",
        "Conventions (the documents' signs): errors e = ref - meas; the feedback gains are\n"
        "negative (negative feedback, ERRATA common). Step functions take ABSOLUTE measurements\n"
        "and return ABSOLUTE commands: the bias current I_0 (and the coil voltage R I_0) are fed\n"
        "forward, the clamps act on the absolute current reference and voltage. States are\n"
        "deviations from the operating point: init puts the controller at rest there.",
        "",
        _timing(design, blocks, s.prefix),
        "",
        *analysis,
        *(["", "WARNINGS:", *(f"- {comment_text(m, 400)}" for m in warnings)] if warnings else []),
    )
    w.line(f"#ifndef {guard}")
    w.line(f"#define {guard}")
    w.line()
    w.line("#include <stdint.h>")
    w.line()
    _operating_point(w, design, blocks)
    if s.fixed is None:
        for block in blocks.values():
            block_c(w, block)
        duty_section(w, cfg.drive.dc_link)
    else:
        from levtune.firmware import fixedpoint, fixedpoint_c

        fixed = fixedpoint.quantise(design, s.fixed)
        fixedpoint_c.emit(w, fixed)
        warnings.extend(fixed.warnings)
    if cfg.sensorless is not None:
        from levtune.firmware import sensorless, sensorless_c

        if s.fixed is None:
            warnings.extend(sensorless_c.emit(w, sensorless.plan(cfg)))
        else:
            from levtune.firmware import sensorless_q31

            fixed_plan = sensorless_q31.fixed_plan(cfg, s.fixed)
            warnings.extend(sensorless_c.emit(w, fixed_plan.plan, fixed_plan))
    if cfg.excitation is not None:
        from levtune.firmware import excitation, excitation_c

        excitation_c.emit(w, excitation.plan_of(cfg), cfg.excitation.injection)
    if cfg.sensors is not None:
        sensor_section(w, cfg.sensors, s.fixed, design)
    if s.target == "stm32":
        warnings.extend(stm32_section(w, design, s))
    elif s.target == "c2000":
        warnings.extend(c2000_section(w, blocks))
    w.line()
    w.line(f"#endif /* {guard} */")
    return Header(w.text(), tuple(dict.fromkeys(warnings)))


# ---------------------------------------------------------------------------------------------
# Sections


def _operating_point(w: Writer, design, blocks) -> None:
    cfg, op = design.config, design.operating_point
    w.comment("Operating point, limits and timing (SI units).")
    w.define("X0", c_float(op.gap), "m, air gap of the operating point x0")
    w.define("I0", c_float(op.bias_current), "A, bias current I_0 (fed forward)")
    w.define("V0", c_float(op.resistance * op.bias_current), "V, coil voltage R I_0 (fed forward)")
    w.define("K_I", c_float(op.k_i), "N/A, force-current coefficient k_i")
    w.define("K_X", c_float(op.k_x), "N/m, force-gap coefficient k_x (negative stiffness)")
    w.define("GAP_MIN", c_float(cfg.actuator.gap_range[0]), "m")
    w.define("GAP_MAX", c_float(cfg.actuator.gap_range[1]), "m")
    w.define("I_MIN", c_float(cfg.drive.current_limits[0]), "A, current reference clamp")
    w.define("I_MAX", c_float(cfg.drive.current_limits[1]), "A, current reference clamp")
    w.define("V_DC", c_float(cfg.drive.dc_link), "V, DC link; voltage clamp +-V_DC")
    w.define("PWM_FREQUENCY", c_float(cfg.drive.pwm_frequency), "Hz")
    for name, block in blocks.items():
        w.define(f"{name.upper()}_TS", c_float(block.dt), f"s, {name.replace('_', '-')} sample time")
    if "current" in blocks:
        w.define("OVERSAMPLING", f"{cfg.oversampling}u", "current samples per gap sample")
    w.line()
    w.comment("Designed gains in physical units (documents' signs).")
    cur, gap = design.current_loop, design.gap_loop
    if cur is not None:
        what = "magnitude optimum" if cur.method == "magnitude-optimum" else cur.method
        w.define("CURRENT_KP", c_float(cur.applied_kp), f"V/A, applied ({what}: {cur.kp:.6g})")
        w.define("CURRENT_TN", c_float(cur.applied_tn), f"s, applied ({what}: {cur.tn:.6g})")
        w.define("CURRENT_KI", c_float(cur.applied_ki), "V/(A s) = KP/TN")
    if gap is not None and gap.pid is not None:
        pid = gap.pid
        w.define("GAP_KC", c_float(pid.kc), "-, spring-constant factor c = K_c k_x")
        w.define("GAP_K_PID", c_float(pid.k_pid), "A/m, K_PID (negative)")
        w.define("GAP_TN", c_float(pid.tn), "s, reset time T_N")
        w.define("GAP_TV", c_float(pid.tv), "s, derivative time T_V")
        w.define("GAP_TF", c_float(pid.tv / gap.derivative_filter_n), f"s, derivative filter T_V/N, N = {gap.derivative_filter_n:g}")
        w.define("GAP_KI", c_float(pid.k_pid / pid.tn), "A/(m s), parallel form K_PID/T_N")
        w.define("GAP_KD", c_float(pid.k_pid * pid.tv), "A s/m, parallel form K_PID T_V")
        w.line(f"/* gap derivative on the {gap.derivative_on} */")
    if gap is not None and gap.pd is not None:
        pd = gap.pd
        w.define("GAP_K_P", c_float(pd.k_p), "A/m, CDM PD k_P (thesis Eq. 3.2)")
        w.define("GAP_K_D", c_float(pd.k_d), "A s/m, k_D")
        w.define("GAP_TAU_D", c_float(pd.tau_d), "s, approximate-derivative time constant tau_D")
        w.define("GAP_K_REF", c_float(pd.k_ref), "A/m, set-point gain k_ref")
    for fb, name in ((design.state_feedback, "STATE_FEEDBACK"), (design.zero_power, "ZERO_POWER")):
        if fb is not None:
            w.define(f"{name}_K1", c_float(fb.k[0]), "V/m, on dx")
            w.define(f"{name}_K2", c_float(fb.k[1]), "V s/m, on dx'")
            w.define(f"{name}_K3", c_float(fb.k[2]), "V/A, on di")
    if design.state_feedback is not None:
        w.define("STATE_FEEDBACK_K_REF", c_float(design.state_feedback.k_ref), "V/m, set-point gain")
    if design.zero_power is not None:
        w.define("ZERO_POWER_KE", c_float(design.zero_power.ke), "V/(A s), current-integral gain k_e")
    if design.observer is not None:
        w.define("OBSERVER_L1", c_float(design.observer.l1), "1/s, observer gain l1 (thesis Eq. 4.18)")
        w.define("OBSERVER_L2", c_float(design.observer.l2), "1/s^2, l2")
    if design.dob is not None:
        q = design.dob.q_den
        w.define("DOB_Q2", c_float(q[0]), "s^2, Q(s) = 1/(Q2 s^2 + Q1 s + 1) (thesis Eq. 4.20)")
        w.define("DOB_Q1", c_float(q[1]), "s")
    if design.zero_current is not None:
        w.define("ZERO_CURRENT_KR", c_float(design.zero_current.gain), "m/(A s), gap_ref -= K_r * integral(i dt)")
    w.line()


