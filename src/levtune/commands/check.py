"""``levtune check``: the CI gate for config changes.

Each config is loaded, validated and designed, then its ``[requirements]`` (config.Requirements;
a key left out keeps its default) are evaluated on the as-run loop, model (c): discrete
stability at the configured sample times (always), phase margin, lower and upper gain margins,
delay margin, peak sensitivity, symmetric disk margin, ISO 14839-3 zone, damping of the least-damped closed-loop pair,
current-loop/gap-loop bandwidth separation, the DC link's voltage reserve (pipeline.headroom),
the gap step (default 0.1 mm) on the nonlinear plant as run without voltage or current-command
saturation, end-stop contact or a current outside the limits, the standard deviations of gap and
current that the measurement noise causes (levtune.loop.noise), and overshoot, settling time,
lift-off and energy on the config's [[simulate.scenario]] (the nonlinear plant as run,
``levtune simulate``). With ``headers`` the committed C header of each config must equal the one
``levtune export-header`` would write with the options it records (commands.check_header).
``export_failures`` is the same evaluation for export-header, which refuses a failing design.

Pure apart from reading the configs and headers it is given: it returns reports, the formatters
turn them into text, JSON, GitHub workflow annotations or JUnit XML, and ``exit_code`` gives
ruff's convention (0 clean, 1 a requirement failed, 2 a config is invalid; 2 wins).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from levtune.commands.check_output import (
    key_lines,
    lookup_line,
)
from levtune.commands.check_header import header_result
from levtune.commands.check_result import (
    RELATION_TEXT,
    ConfigReport,
    Result,
    compare,
    db_text,
    deg_text,
    disk_text,
    eng_text,
    exit_code,
    failing_requirements,
    spectral_radius,
    zone_limit,
)
from levtune.errors import ConfigError, UnstableDesignError
from levtune.report.format import loop_break

__all__ = ["ConfigReport", "Result", "check_config", "check_file", "check_paths", "evaluate", "exit_code",
           "headers_dir"]

DESIGN_KEYS = ("gap_loop.kc", "gap_loop", "zero_power", "current_loop")
"""Where a finding about a default requirement points: the first of these keys the config has
(the paper cascade's kc, the gain that trades these margins, else the gap controller's table)."""
DEFAULT_LINES = {"min_voltage_reserve": "drive.dc_link"}
"""Where a finding about these default requirements points instead (the voltage reserve: at the
DC link)."""

# ---------------------------------------------------------------------------------------------
# Finding the configs


def config_paths(paths, skipped: list[tuple[str, str]] | None = None) -> list[tuple[str, ConfigError | None]]:
    """The config files named by ``paths``: files as given, directories searched recursively
    for ``*.toml`` (sorted), of which those that are no levtune config (``not_a_config``) are
    left out and appended to ``skipped`` as (path, reason). A missing path or a directory
    without configs is an error entry."""
    found: list[tuple[str, ConfigError | None]] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            files, others = [], 0
            for p in sorted(p for p in path.rglob("*.toml") if p.is_file()
                            and not any(part.startswith(".") for part in p.relative_to(path).parts)):
                reason = not_a_config(p)
                if reason is None:
                    files.append(p)
                    continue
                others += 1
                if skipped is not None:
                    skipped.append((str(p), reason))
            if not files:
                besides = f" ({others} *.toml skipped: not levtune configs)" if others else ""
                found.append((str(path), ConfigError(f"no *.toml config under this directory{besides}",
                                                     file=str(path))))
            found.extend((str(p), None) for p in files)
        elif path.exists():
            found.append((str(path), None))
        else:
            found.append((str(path), ConfigError("no such file or directory", file=str(path))))
    return found


STARTER = "the unedited starter config of levtune init"


def not_a_config(path: Path) -> str | None:
    """Why the TOML file ``path`` found in a directory is not a levtune config, judged by its
    content, or None if it is one (or cannot be read: check_file then reports why): a config
    has the schema's required top-level tables ([actuator], [drive]), at least one of them (so
    that a config missing one is still checked and reported); the starter config of ``levtune
    init``, unedited, describes no actuator of the user's (pyproject.toml and the package's own
    template are the files this leaves out)."""
    import re
    import tomllib

    from levtune.config import Config
    from levtune.files import CONFIG_SIZE_LIMIT, read_text, starter_config

    try:
        text = read_text(path, limit=CONFIG_SIZE_LIMIT)
    except ConfigError:
        return None
    if text == starter_config().replace("\r\n", "\n"):
        return STARTER
    tables = [name for name, field in Config.model_fields.items() if field.is_required()]
    no_table = f"no [{'] or ['.join(tables)}] table"
    try:
        keys = set(tomllib.loads(text))
    except (tomllib.TOMLDecodeError, ValueError, RecursionError, MemoryError):  # judged by its table headers
        names = "|".join(tables)
        has = re.search(rf"(?m)^[ \t]*(\[[ \t]*({names})\b(?!-)|({names})[ \t]*[.=])", text)
        return None if has else no_table
    return None if keys & set(tables) else no_table


def skipped_line(skipped: list[tuple[str, str]], shown: int = 3) -> str:
    """One line: how many TOML files were left out as no levtune config, and why (at most
    ``shown`` names for each reason)."""
    by_reason: dict[str, list[str]] = {}
    for path, reason in skipped:
        by_reason.setdefault(reason, []).append(path)
    parts = [", ".join(files[:shown]) + (f" and {len(files) - shown} more" if len(files) > shown else "")
             + f" ({reason})" for reason, files in by_reason.items()]
    n = len(skipped)
    what = "file that is not a levtune config" if n == 1 else "files that are not levtune configs"
    return f"skipped {n} *.toml {what}: " + "; ".join(parts)


def headers_dir(raw: str) -> Path:
    """The ``--headers`` option as given (a string: ``Path("")`` would be the current folder):
    an existing directory, else ConfigError naming the option."""
    from levtune.files import shown_path

    if not raw:
        raise ConfigError("--headers is empty; give the directory holding the committed headers, "
                          "e.g. include")
    if "\0" in raw or not os.path.isdir(raw):  # isdir: False, never an OSError, for any string
        raise ConfigError("--headers must be an existing directory holding the committed headers",
                          file=shown_path(raw.replace("\0", "\\0")))
    return Path(raw)


def check_paths(paths, headers: Path | None = None, skipped: list[tuple[str, str]] | None = None) -> list[ConfigReport]:
    """Check every config named by ``paths`` (see config_paths; the TOML files in directories
    that are no levtune config go to ``skipped``); ``headers``: the directory holding the
    committed headers, or None to skip the header gate."""
    if headers is not None and not os.path.isdir(headers):  # never an OSError
        raise ConfigError("--headers must be an existing directory holding the committed headers",
                          file=str(headers))
    reports = []
    for file, error in config_paths(paths, skipped):
        if error is not None:
            reports.append(ConfigReport(file, None, _error_results(error, file, {})))
        else:
            reports.append(check_file(file, headers))
    return reports


def check_file(file: str, headers: Path | None = None) -> ConfigReport:
    """Load, validate, design and check one config file."""
    from levtune.config import parse_config
    from levtune.files import CONFIG_SIZE_LIMIT, read_text

    lines: dict[str, int] = {}
    try:
        text = read_text(file, limit=CONFIG_SIZE_LIMIT)
    except ConfigError as exc:
        return ConfigReport(file, None, _error_results(exc, file, lines))
    lines = key_lines(text)
    try:
        config = parse_config(text, file=file)
    except ConfigError as exc:
        return ConfigReport(file, None, _error_results(exc, file, lines))
    results, design = evaluate(config, file=file, lines=lines)
    if headers is not None and design is not None:
        try:
            results.append(header_result(design, file, Path(headers), failing_requirements(results)))
        except ConfigError as exc:
            results.extend(_error_results(exc.with_file(file), file, lines))
    return ConfigReport(file, config.actuator.name, tuple(results))


def _error_results(error: ConfigError, file: str, lines: dict[str, int]) -> tuple[Result, ...]:
    """One finding per problem of ``error``, each at the TOML line of its key."""
    problems = list(error.problems)
    if error.unlisted:
        problems.append(("", f"... and {error.unlisted} more problems"))
    return tuple(Result(key=key, name="config", status="error", measured=None, required=None, unit="",
                        relation="", default=False, message=message, file=error.file or file,
                        line=lookup_line(lines, key)) for key, message in problems)


# ---------------------------------------------------------------------------------------------
# Requirements


def check_config(config, *, file: str = "<config>", lines: dict[str, int] | None = None) -> list[Result]:
    """Evaluate the requirements of a validated ``config`` on its as-run design."""
    return evaluate(config, file=file, lines=lines)[0]


def evaluate(config, *, file: str = "<config>", lines: dict[str, int] | None = None, designed=None):
    """(results, design): check_config and the design it evaluated (None when none exists);
    ``designed``: the config's design (reference_models=False) when the caller has it already."""
    from levtune.config import Requirements
    from levtune.pipeline.headroom import design_headroom, percent
    from levtune.pipeline.run import design

    lines = lines or {}
    req = config.requirements or Requirements()
    explicit = set(config.requirements.model_fields_set) if config.requirements else set()

    design_key = next((k for k in DESIGN_KEYS if k in lines), "")

    def where(name: str) -> tuple[str, int, bool]:
        key = f"requirements.{name}"
        if name in explicit:
            return key, lookup_line(lines, key), False
        return key, lookup_line(lines, DEFAULT_LINES.get(name, design_key)), True

    try:
        d = designed if designed is not None else design(config, reference_models=False)
    except UnstableDesignError as exc:
        line = lookup_line(lines, exc.key)
        return [Result("stability", "discrete stability", "fail", False, True, "", "equal", True,
                       f"not stable as run: {exc.message}", file, line)], None
    except ConfigError as exc:
        return _error_results(exc.with_file(file), file, lines), None

    loop = d.closed_loop
    cut = f"loop cut at {loop_break(d)}"
    out: list[Result] = []

    def add(name, label, measured, required, unit, relation, text_measured, text_required):
        key, line, default = where(name)
        ok = compare(measured, required, relation)
        suffix = " (default)" if default else ""
        message = f"{text_measured}, required {RELATION_TEXT[relation]} {text_required}{suffix}"
        out.append(Result(key, label, "pass" if ok else "fail", measured, required, unit, relation,
                          default, message, file, line))

    current = d.current_loop_analysis
    radius = max(spectral_radius(loop.poles_z), spectral_radius(current.poles_z if current else None))
    timing = f"gap loop {eng_text(loop.dt, 's')}" + (f", current loop {eng_text(current.dt, 's')}" if current else "")
    out.append(Result("stability", "discrete stability", "pass", True, True, "", "equal", True,
                      f"stable as run ({timing} sampling; largest |z| {radius:.4f} < 1)",
                      file, lookup_line(lines, design_key)))
    add("min_phase_margin", "phase margin", loop.phase_margin_deg, req.min_phase_margin, "deg", ">=",
        f"phase margin {deg_text(loop.phase_margin_deg)} as run ({cut})", deg_text(req.min_phase_margin, "g"))
    add("min_gain_margin_lower", "lower gain margin", loop.gain_margin_lower_db, req.min_gain_margin_lower,
        "dB", ">=", f"lower gain margin {db_text(loop.gain_margin_lower_db)} (gain reduction that destabilises, {cut})",
        db_text(req.min_gain_margin_lower, "g"))
    add("min_gain_margin_upper", "upper gain margin", loop.gain_margin_upper_db, req.min_gain_margin_upper,
        "dB", ">=", f"upper gain margin {db_text(loop.gain_margin_upper_db)} (gain increase that destabilises, {cut})",
        db_text(req.min_gain_margin_upper, "g"))
    if req.min_delay_margin is not None:
        add("min_delay_margin", "delay margin", loop.delay_margin_s, req.min_delay_margin, "s", ">=",
            f"delay margin {eng_text(loop.delay_margin_s, 's')}", eng_text(req.min_delay_margin, "s"))
    if req.max_peak_sensitivity is not None:
        add("max_peak_sensitivity", "peak sensitivity", loop.peak_sensitivity, req.max_peak_sensitivity, "",
            "<=", f"peak sensitivity Ms {loop.peak_sensitivity:.3g} ({cut})", f"{req.max_peak_sensitivity:g}")
    if req.max_peak_sensitivity_iso is not None:
        add("max_peak_sensitivity_iso", "peak sensitivity at the gap sensor", loop.iso_peak_sensitivity,
            req.max_peak_sensitivity_iso, "", "<=",
            f"peak sensitivity Ms {loop.iso_peak_sensitivity:.4g} at the gap sensor (ISO 14839-3)",
            f"{req.max_peak_sensitivity_iso:g}")
    if req.min_disk_margin is not None:
        add("min_disk_margin", "disk margin", loop.disk_margin, req.min_disk_margin, "", ">=",
            f"disk margin α {loop.disk_margin:.3f} as run ({disk_text(loop.disk_margin)})",
            f"{req.min_disk_margin:g} ({disk_text(req.min_disk_margin)})")
    voltage = design_headroom(d, req.step_gap)
    add("min_voltage_reserve", "voltage reserve", voltage.reserve, req.min_voltage_reserve, "", ">=",
        f"voltage reserve {percent(voltage.reserve)} as run ({voltage.text()})", percent(req.min_voltage_reserve))
    zone = loop.iso14839_zone or "D"
    add("max_iso14839_zone", "ISO 14839-3 zone", zone, req.max_iso14839_zone, "", "<=",
        f"ISO 14839-3 zone {zone} (Ms {loop.iso_peak_sensitivity:.4g} at the gap sensor)",
        f"zone {req.max_iso14839_zone}{zone_limit(req.max_iso14839_zone)}")
    if req.min_damping is not None:
        dom = loop.dominant
        add("min_damping", "damping", dom.zeta, req.min_damping, "", ">=",
            f"damping {dom.zeta:.3f} of the least-damped closed-loop pair ({eng_text(dom.fn, 'Hz', 3)})",
            f"{req.min_damping:g}")
    if req.min_bandwidth_separation is not None and current is None:
        out.append(_not_applicable(where("min_bandwidth_separation"), file, "bandwidth separation",
                                   f"this {d.kind} design has no current loop"))
    elif req.min_bandwidth_separation is not None:
        ratio = d.current_loop_bandwidth / loop.crossover if loop.crossover > 0 else math.inf
        add("min_bandwidth_separation", "bandwidth separation", ratio, req.min_bandwidth_separation, "",
            ">=", f"bandwidth separation {ratio:.3g} (current loop {eng_text(d.current_loop_bandwidth / (2 * math.pi), 'Hz', 3)}"
            f" / gap-loop crossover {eng_text(loop.crossover / (2 * math.pi), 'Hz', 3)})",
            f"{req.min_bandwidth_separation:g}")
    place = where("max_step_current" if req.max_step_current is not None else "step_gap")
    try:  # with [schedule] the step runs the scheduled controller, whose table may be refused
        out.append(step_current_result(d, req, place, file))
    except ConfigError as exc:
        if config.schedule is None:
            raise
        return [*out, *_error_results(exc.with_file(file), file, lines)], d
    for name, label, unit in (("max_gap_noise", "gap", "m"), ("max_current_noise", "current", "A")):
        limit = getattr(req, name)
        if limit is None:
            continue
        from levtune.pipeline.noise import requirement_noise_std

        try:
            std = requirement_noise_std(config, d.loop_parts, name, d.operating_point)
        except ConfigError as exc:
            out.extend(_error_results(exc.with_file(file), file, lines))
            continue
        measured = getattr(std, label)
        add(name, f"{label} noise", measured, limit, unit, "<=",
            f"{label} noise std {eng_text(measured, unit)} as run", eng_text(limit, unit))
    schedule = None
    if config.schedule is not None:
        from levtune.commands.schedule import ScheduleCheck

        try:
            schedule = ScheduleCheck(config)
        except ConfigError as exc:
            out.extend(_error_results(exc.with_file(file), file, lines))
    out.extend(simulation_results(d, req, where, add, file, run=schedule.run if schedule is not None else None))
    if schedule is not None:  # every requirement at the schedule's worst point, the scenarios off the stops
        for name, label, ok, measured, required, unit, relation, message in schedule.findings(req):
            key, line, default = where(name) if name != "schedule" else ("schedule", lookup_line(lines, "schedule"), False)
            out.append(Result(key, label, "pass" if ok else "fail", measured, required, unit, relation,
                              default, message, file, line))
    if config.envelope is not None:  # every requirement at the envelope's worst point
        from levtune.commands.envelope import check_findings

        for name, label, ok, measured, required, unit, relation, message in check_findings(config, d, req):
            key, line, default = where(name) if name != "envelope" else ("envelope", lookup_line(lines, "envelope"), False)
            out.append(Result(key, label, "pass" if ok else "fail", measured, required, unit, relation,
                              default, message, file, line))
    elif req.min_yield is not None:
        out.append(_not_applicable(where("min_yield"), file, "yield", "the config has no [envelope]"))
    return out, d


def simulation_results(d, req, where, add, file: str, run=None) -> list[Result]:
    """max_overshoot, max_settling_time, lift_off, max_energy on the config's scenarios
    (simulation.requirements.requirement_findings, each scenario run by ``run``: with a
    [schedule], the scheduled controller); ``add`` appends the comparisons, the errors come back."""
    from levtune.simulation.requirements import requirement_findings

    try:
        findings = requirement_findings(d, req, run=run)
    except ConfigError as exc:
        key = exc.key or "requirements"
        return [Result(key, "simulation", "error", None, None, "", "", False, exc.message, file,
                       where(key.removeprefix("requirements."))[1] if key.startswith("requirements.") else 0)]
    for name, label, measured, required, unit, relation, text_measured, text_required in findings:
        add(name, label, measured, required, unit, relation, text_measured, text_required)
    return []


def _not_applicable(where: tuple[str, int, bool], file: str, name: str, reason: str) -> Result:
    key, line, _ = where
    return Result(key, name, "error", None, None, "", "", False,
                  f"cannot be checked: {reason}; remove {key}", file, line)


def step_response(d, step_gap: float):
    """The gap step of the step-current check on the nonlinear plant as run, over the default
    duration (commands.simulate.step_current: the compiled kernel, a few ms; with [schedule] the
    scheduled controller)."""
    from levtune.commands.simulate import step_current

    return step_current(d, step_gap)


def step_current_result(d, req, where: tuple[str, int, bool], file: str) -> Result:
    """The simulated gap step of ``req.step_gap`` (default config.requirements.DEFAULT_STEP_GAP;
    the reference controllers with the configured derivative form, clamps included, on the
    nonlinear plant; see step_response), for every design kind (the zero-power loop, without a
    gap set point, is released step_gap from its equilibrium). It fails when the loop leaves
    the analysed one on that step: the voltage command reaches +-drive.dc_link, the current
    command reaches drive.current_limits, or the carrier touches an end stop; and when the coil
    current leaves drive.current_limits (and +-max_step_current). The message names the causes
    in that order, the voltage limit first: where the link saturates, the current cannot follow
    its command, and the current command runs into its own limit because of it. The
    voltage-output loops (state feedback, zero power) have no current command; the finding says so."""
    import numpy as np

    from levtune.simulation.linear import has_gap_reference
    from levtune.simulation.requirements import step_events, step_limits

    key, line, _ = where
    low, high = step_limits(d.config, req)
    response = step_response(d, req.step_gap)
    i_min, i_max = float(response.current.min()), float(response.current.max())
    events = step_events(response, d.config)
    found = [(float(np.argmax(held)) * response.dt, float(np.count_nonzero(held)) * response.dt, what)
             for what, held in events if held.any()]
    causes = [f"{what} at {eng_text(at, 's', 3)} (for {eng_text(span, 's', 3)})" for at, span, what in found]
    in_order = all(a[0] <= b[0] for a, b in zip(found, found[1:]))
    ok = low <= i_min and i_max <= high and not causes
    peak = max(abs(i_min), abs(i_max))
    step = (f"step of {eng_text(req.step_gap, 'm')}" if has_gap_reference(d) else
            f"release {eng_text(req.step_gap, 'm')} from equilibrium (zero power: no gap set point)")
    note = f"; {(', then ' if in_order else '; ').join(causes)}" if causes else ""
    message = (f"{step} on the nonlinear plant as run{note}; current {eng_text(i_min, 'A', 3)} to "
               f"{eng_text(i_max, 'A', 3)} (peak |i| {eng_text(peak, 'A', 3)}), required within "
               f"[{eng_text(low, 'A', 3)}, {eng_text(high, 'A', 3)}] without saturating or touching an end stop"
               + (" (default)" if where[2] else ""))
    if not np.isfinite(response.i_ref).any():
        message += (f"; the {d.kind} loop commands the coil voltage, so there is no current command "
                    "whose saturation could be checked")
    return Result(key, "gap step", "pass" if ok else "fail", [i_min, i_max], [low, high], "A", "within",
                  where[2], message, file, line)


def export_failures(config, file: str, design) -> tuple[tuple[str, str], ...]:
    """The requirements the design to export fails (``failing_requirements``), evaluated as
    ``levtune check`` evaluates them; ConfigError for a requirement that cannot be evaluated (the
    config error check reports). Nothing for an as-run unstable design (exported only with
    --force, which the header records as such)."""
    current = design.current_loop_analysis
    if not design.closed_loop.stable or (current is not None and not current.stable):
        return ()
    results, _ = evaluate(config, file=file, designed=design)
    for r in results:
        if r.status == "error":
            raise ConfigError(r.message, key=r.key)
    return failing_requirements(results)
