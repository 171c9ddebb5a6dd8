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
import re
from dataclasses import dataclass, field

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware import controllers, reference
from levtune.firmware.c_writer import (
    Writer,
    block_c,
    c_float,
    c_identifier,
    comment_text,
    margins_text,
)

TARGETS = ("generic", "stm32", "c2000")
FIXED_FORMATS = ("q15", "q31")
DEFAULT_PREFIX = "levtune_"
DEFAULT_TIMER_CLOCK = 216e6
PREFIX_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,23}")


@dataclass(frozen=True)
class Settings:
    """What to emit: target, identifier prefix, fixed-point format (None = float32), timer clock
    [Hz] for stm32, and force (emit an unstable design with a warning)."""

    target: str = "generic"
    prefix: str = DEFAULT_PREFIX
    fixed: str | None = None
    timer_clock: float = DEFAULT_TIMER_CLOCK
    force: bool = False


@dataclass(frozen=True)
class Header:
    """The header text and the warnings the CLI prints (also written into the header)."""

    text: str
    warnings: tuple[str, ...] = field(default=())


def check_prefix(prefix: str, key: str = "--prefix") -> str:
    """A valid identifier prefix (letter first, letters, digits, '_', at most 24 characters)."""
    if not isinstance(prefix, str) or not PREFIX_PATTERN.fullmatch(prefix):
        raise ConfigError(
            f"prefix {prefix!r} is not a C identifier prefix: use a letter followed by letters, digits "
            "or '_' (at most 24 characters), e.g. 'levtune_' or 'maglev1_'", key=key)
    return prefix


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def settings_for(config, *, target: str | None = None, prefix: str | None = None, fixed: str | None = None,
                 timer_clock=None, force: bool = False) -> Settings:
    """Settings from the config's [export] section, each overridden by a command-line value
    that is not None; validated (ConfigError naming the option)."""
    ex = config.export
    target = target if target is not None else (ex.target if ex else "generic")
    if target not in TARGETS:
        raise ConfigError(f"unknown target {target!r}; valid: {', '.join(TARGETS)}", key="--target")
    prefix = check_prefix(prefix if prefix is not None else (ex.prefix if ex else DEFAULT_PREFIX))
    fixed = fixed if fixed is not None else (ex.fixed if ex else None)
    if fixed is not None and fixed not in FIXED_FORMATS:
        raise ConfigError(f"unknown fixed-point format {fixed!r}; valid: {', '.join(FIXED_FORMATS)}", key="--fixed")
    if timer_clock is None:
        clock = ex.timer_clock if ex else DEFAULT_TIMER_CLOCK
    else:
        clock = _frequency(timer_clock)
    return Settings(target, prefix, fixed, clock, force)


def _frequency(value) -> float:
    try:
        clock = float(value)
    except (TypeError, ValueError):
        from levtune.config.units import to_si

        try:
            clock = to_si(str(value), "Hz")
        except ValueError as exc:
            raise ConfigError(str(exc), key="--timer-clock") from None
    if not np.isfinite(clock) or clock <= 0:
        raise ConfigError(f"timer clock must be a positive frequency, got {value!r}", key="--timer-clock")
    return clock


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
    return render(d, config_name=source.name, config_bytes=source.read_bytes(), settings=settings).text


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


def render(design, *, config_name: str, config_bytes: bytes, settings: Settings,
           version: str | None = None) -> Header:
    """The header for ``design`` (see module docstring). ``config_name`` and ``config_bytes`` are
    the config file's name and contents (provenance); raises ConfigError on a refusal."""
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
    if not design.closed_loop.stable or (current_analysis is not None and not current_analysis.stable):
        if not s.force:
            raise ConfigError("the discrete closed loop as run is unstable; levtune refuses to export it "
                              "(--force writes it anyway, with a warning in the header)")
        warnings.append("FORCED EXPORT: the discrete closed loop as run is UNSTABLE; do not run this")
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
        f"sha256     {sha256(config_bytes)}",
        f"actuator   {comment_text(cfg.actuator.name)}",
        f"target     {s.target} ({target_notes[s.target]}),\n           {fmt}, prefix {s.prefix}",
        "",
        "Do not edit: regenerate with `levtune export-header`. The same config gives the same bytes.",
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
        _duty(w, cfg.drive.dc_link)
    else:
        from levtune.firmware import fixedpoint

        fixed = fixedpoint.quantise(design, s.fixed)
        fixedpoint.emit(w, fixed)
        warnings.extend(fixed.warnings)
    if cfg.sensors is not None:
        _sensors(w, cfg.sensors, s.fixed, design)
    if s.target == "stm32":
        warnings.extend(_stm32(w, design, s))
    elif s.target == "c2000":
        warnings.extend(_c2000(w, blocks))
    w.line()
    w.line(f"#endif /* {guard} */")
    return Header(w.text(), tuple(dict.fromkeys(warnings)))


def vendor_dcl_version() -> str:
    from levtune.firmware.vendor import DCL_VERSION

    return DCL_VERSION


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


def _duty(w: Writer, dc_link: float) -> None:
    p = w.prefix
    w.comment("Bipolar H-bridge: duty = 0.5 + v / (2 V_dc), clamped to [0, 1].")
    w.define("DUTY_SCALE", c_float(reference.duty_scale(dc_link)), "1/V, 1/(2 V_dc)")
    w.line(f"static inline float {p}duty_from_voltage(float v)\n{{\n"
           f"    float d = 0.5f + v * {w.up}DUTY_SCALE;\n"
           "    if (d > 1.0f) {\n        d = 1.0f;\n    } else if (d < 0.0f) {\n        d = 0.0f;\n    }\n"
           "    return d;\n}")
    w.line()


def sensor_scales(sensors) -> dict[str, tuple[float, float, str]]:
    """ADC counts -> SI per configured sensor: {name: (scale [unit/count], offset [unit], unit)},
    value = counts * scale + offset."""
    out = {}
    lsb = None if sensors.adc_reference is None else sensors.adc_reference / 2.0 ** sensors.adc_bits
    for name, sensor, unit in (("gap", sensors.gap, "m"), ("current", sensors.current, "A")):
        if sensor is None:
            continue
        per_unit = sensor.counts_per_unit(lsb)  # counts per metre / ampere
        offset_counts = sensor.offset_in_counts(lsb)
        scale = 1.0 / per_unit
        out[name] = (scale, -offset_counts * scale, unit)
    return out


def _sensors(w: Writer, sensors, fixed, design) -> None:
    p = w.prefix
    scales = sensor_scales(sensors)
    w.comment(
        f"Sensors: ADC counts ({sensors.adc_bits} bit"
        + (f", reference {sensors.adc_reference:g} V, 1 LSB = V_ref / 2^bits" if sensors.adc_reference else "")
        + ") to SI units, value = counts * SCALE + OFFSET.")
    for name, (scale, offset, unit) in scales.items():
        up = name.upper()
        w.define(f"{up}_SENSOR_SCALE", c_float(scale), f"{unit}/count")
        w.define(f"{up}_SENSOR_OFFSET", c_float(offset), unit)
        if fixed is None:
            w.line(f"static inline float {p}{name}_from_counts(uint32_t counts)\n{{\n"
                   f"    return (float)counts * {w.up}{up}_SENSOR_SCALE + {w.up}{up}_SENSOR_OFFSET;\n}}")
        w.line()
    if fixed is not None:
        from levtune.firmware import fixedpoint

        fixedpoint.emit_sensors(w, scales, fixed, design)


def _stm32(w: Writer, design, s: Settings) -> list[str]:
    from levtune.firmware import vendor

    warnings = []
    cfg = design.config
    arr, f_actual = vendor.timer_arr(s.timer_clock, cfg.drive.pwm_frequency)
    w.comment(
        "STM32 timer, centre-aligned PWM (counts up to ARR and back): ARR = f_clk / (2 f_PWM).",
        f"Timer clock {s.timer_clock:.9g} Hz (--timer-clock), PWM {cfg.drive.pwm_frequency:.9g} Hz"
        + (f" -> {f_actual:.9g} Hz after rounding ARR" if arr and abs(f_actual - cfg.drive.pwm_frequency) > 1e-9 * f_actual else ""),
        "Compare value for a duty d: CCR = d * ARR.")
    if arr < 2:
        raise ConfigError(f"timer clock {s.timer_clock:g} Hz is too slow for {cfg.drive.pwm_frequency:g} Hz "
                          "centre-aligned PWM (ARR < 2)", key="--timer-clock")
    if arr > 0xFFFF:
        warnings.append(f"ARR = {arr} does not fit a 16-bit timer (TIM1/TIM8); use a 32-bit timer or a prescaler")
    if abs(f_actual - cfg.drive.pwm_frequency) > 1e-3 * cfg.drive.pwm_frequency:
        warnings.append(f"the timer clock gives {f_actual:.6g} Hz PWM, not {cfg.drive.pwm_frequency:g} Hz")
    w.define("TIMER_CLOCK_HZ", f"{int(round(s.timer_clock))}u", "Hz")
    w.define("TIMER_ARR", f"{arr}u", "centre-aligned auto-reload value")
    if s.fixed is None:
        w.line(f"static inline uint32_t {w.prefix}ccr_from_duty(float d)\n{{\n"
               f"    return (uint32_t)(d * (float){w.up}TIMER_ARR + 0.5f);\n}}")
    w.line()
    if design.kind != "paper-cascade":
        w.comment("CMSIS-DSP arm_pid: not emitted. arm_pid is a PID on the error; this design's "
                  f"controller\n({comment_text(design.kind)}) is not one. Use the step functions above.")
        w.line()
        return warnings
    if design.observer is not None:
        w.comment("CMSIS-DSP arm_pid: not emitted. arm_pid differentiates the error; this PID's "
                  "derivative path reads\nthe observer's velocity estimate. Use the step functions above.")
        w.line()
        return warnings
    a = vendor.arm_pid(design)
    an = a.analysis
    title = ("CMSIS-DSP arm_pid_f32 variant of the air-gap PID (arm_pid_instance_f32).",
             "arm_pid is a DIFFERENT controller from gap_step: incremental form\n"
             "  y[n] = y[n-1] + A0 e[n] + A1 e[n-1] + A2 e[n-2],  e = gap_ref - gap_meas,\n"
             "with A0 = Kp + Ki Ts + Kd/Ts, A1 = -Kp - 2 Kd/Ts, A2 = Kd/Ts (Kp = K_PID, Ki = K_PID/T_N,\n"
             "Kd = K_PID T_V): no derivative filter, no anti-windup, derivative on the error (a gap\n"
             "set-point step kicks the current). Its output is the current-reference DEVIATION: add\n"
             f"{w.up}I0 and clamp to [{w.up}I_MIN, {w.up}I_MAX] yourself. CMSIS's instance fields Ki and Kd\n"
             "are per sample (Ki Ts, Kd/Ts), as arm_pid_init_f32 expects them. A0, A1, A2 are exactly\n"
             "what arm_pid_init_f32 computes in float32 from the KP, KI, KD below, so calling it keeps\n"
             "them; levtune analysed these float32 coefficients.",
             f"levtune analysed this variant as run in place of the PID: {margins_text(an)};\n"
             f"high-frequency gain {an.noise_gain * 1e-6:.3g} A/um (gap_step: "
             f"{design.closed_loop.noise_gain * 1e-6:.3g} A/um).")
    if not an.stable and not s.force:
        w.comment(*title, "NOT EMITTED: the closed loop with arm_pid is unstable. Use "
                  f"{w.prefix}gap_step.")
        warnings.append("the CMSIS arm_pid variant of the gap PID is unstable as run; its coefficients "
                        "are left out of the header (use gap_step)")
        return warnings
    if not an.stable:
        warnings.append("FORCED: the CMSIS arm_pid variant is UNSTABLE as run")
    w.comment(*title, *(["WARNING: UNSTABLE, emitted because of --force."] if not an.stable else []))
    w.define("ARM_PID_A0", c_float(a.a0), "A/m")
    w.define("ARM_PID_A1", c_float(a.a1), "A/m")
    w.define("ARM_PID_A2", c_float(a.a2), "A/m")
    kp, ki, kd = a.instance
    w.define("ARM_PID_KP", c_float(kp), "A/m")
    w.define("ARM_PID_KI", c_float(ki), "A/m per sample = K_PID Ts/T_N")
    w.define("ARM_PID_KD", c_float(kd), "A/m per sample = K_PID T_V/Ts")
    w.line(f"/* arm_pid_instance_f32 pid = {w.up}ARM_PID_INIT; ... di = arm_pid_f32(&pid, gap_ref - gap_meas); */")
    w.line(f"#define {w.up}ARM_PID_INIT {{ .A0 = {w.up}ARM_PID_A0, .A1 = {w.up}ARM_PID_A1, "
           f".A2 = {w.up}ARM_PID_A2, .state = {{0.0f, 0.0f, 0.0f}}, \\\n"
           f"    .Kp = {w.up}ARM_PID_KP, .Ki = {w.up}ARM_PID_KI, .Kd = {w.up}ARM_PID_KD }}")
    w.line()
    return warnings


def _c2000(w: Writer, blocks) -> list[str]:
    from levtune.firmware import vendor

    warnings = []
    controllers = []
    if "current" in blocks:
        controllers.append(("CURRENT", blocks["current"], vendor.dcl_pi(blocks["current"])))
    if "gap" in blocks:
        controllers.append(("GAP", blocks["gap"], vendor.dcl_pid(blocks["gap"])))
    w.comment(
        f"TI C2000 Digital Control Library: designated initialisers for {vendor.DCL_VERSION}.",
        "They are the same difference equations as the step functions above (exact rewriting of\n"
        "the analysed matrices), but DCL rounds in its own order and its anti-windup stops\n"
        "integrating whenever the output is clamped. DCL_PI has Imax/Imin (integrator clamp),\n"
        "DCL_PID does not. The sps / css pointers are left NULL: point them at your shadow set\n"
        "and common support structure (css->T = the sample time) before DCL_updatePI/PID.",
        "SIGN NORMALISATION: DCL's update functions reject negative gains. The air-gap PID\n"
        "(K_PID < 0) is therefore fed with displacements towards the stator,\n"
        f"  rk = {w.up}X0 - gap_ref,  yk = {w.up}X0 - gap_meas   (e_DCL = rk - yk = gap_meas - gap_ref),\n"
        "so all its gains are positive; its output is the current-reference deviation (add I0).\n"
        "The current PI already has positive gains with e = i_ref - i_meas (rk = i_ref, yk = i_meas).",
        *([] if controllers else ["This design has no PI/PID block: nothing to emit for DCL."]))
    for tag, block, dcl in controllers:
        if dcl.reason:
            w.comment(f"{dcl.kind} for the {block.title}: NOT EMITTED, {comment_text(dcl.reason, 300)}.")
            warnings.append(f"c2000: {dcl.kind} for the {block.name} loop not emitted: {dcl.reason}")
            continue
        rk = dcl.rk.replace("X0", f"{w.up}X0")
        yk = dcl.yk.replace("X0", f"{w.up}X0")
        ff = f"{w.up}{'V0' if tag == 'CURRENT' else 'I0'}"
        call = (f"{dcl.run}(&ctrl, {rk}, {yk})" if dcl.kind == "DCL_PI"
                else f"{dcl.run}(&ctrl, {rk}, {yk}, 1.0f)")
        w.comment(f"{dcl.kind} for the {block.title}, run with {dcl.run} ({dcl.form}):",
                  f"  out = {ff} + {call};")
        f = dcl.fields
        units = vendor.dcl_units(dcl)
        for k, v in f.items():
            w.define(f"DCL_{tag}_{k.upper()}", c_float(v), units.get(k, ""))
        w.define(f"DCL_{tag}_T", c_float(block.dt), "s, css->T")
        members = [k for k in f]
        if dcl.kind == "DCL_PI":
            active = ("Kp", "Ki", "i10", "Umax", "Umin", "i6", "i11", "Imax", "Imin")
            state = {"i10": "0.0f", "i6": "1.0f", "i11": "0.0f"}
        else:
            active = ("Kp", "Ki", "Kd", "Kr", "c1", "c2", "d2", "d3", "i10", "i14", "Umax", "Umin")
            state = {"d2": "0.0f", "d3": "0.0f", "i10": "0.0f", "i14": "1.0f"}
        init = ", ".join(f".{k} = {state[k] if k in state else f'{w.up}DCL_{tag}_{k.upper()}'}" for k in active)
        sps = ", ".join(f".{k} = {w.up}DCL_{tag}_{k.upper()}" for k in members)
        w.line(f"#define {w.up}DCL_{tag}_INIT {{ {init} }}")
        w.line(f"#define {w.up}DCL_{tag}_SPS_INIT {{ {sps} }}")
        w.line()
    return warnings
