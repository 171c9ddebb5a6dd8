"""``levtune schedule``: the gain table of the config's [schedule], its frozen-point analysis at
every breakpoint and midpoint, and (unless --no-simulate) the runs while the gap moves, as
tables or JSON."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from levtune.errors import ConfigError


def load_schedule_config(path: Path):
    """The config with its [schedule] (ConfigError naming the section when it has none)."""
    from levtune.config import load_config

    config = load_config(path)
    if config.schedule is None:
        raise ConfigError("has no [schedule] section: give at least points and gap_range (see the config "
                          "reference and docs/scheduling.md)", file=str(path), key="schedule")
    return config


def run(config_path: Path, *, json: bool = False, simulate: bool = True, console=None) -> int:
    """Analyse (and simulate) the schedule and print it; the exit code (0)."""
    from levtune.report import schedule as report
    from levtune.schedule.analysis import analyse_schedule

    from levtune.pipeline.parts import float64_guard

    config = load_schedule_config(config_path)
    try:
        with float64_guard(config):
            analysis = analyse_schedule(config)
            motion = None
            if simulate:
                from levtune.schedule.simulate import motion as run_motion

                motion = run_motion(analysis)
    except ConfigError as exc:
        raise exc.with_file(str(config_path)) from None
    if json:
        report.write_json(sys.stdout, analysis, motion)
    else:
        from levtune.commands.console import console as terminal

        report.print_report(console or terminal(), analysis, motion)
    return 0


Finding = tuple[str, str, bool, object, object, str, str, str]
"""(requirement name or "schedule", label, passed, measured, required, unit, relation, message)."""
JUDGED = (("min_phase_margin", "phase_margin_deg", "phase margin", "deg"),
          ("min_gain_margin_lower", "gain_margin_lower_db", "lower gain margin", "dB"),
          ("min_gain_margin_upper", "gain_margin_upper_db", "upper gain margin", "dB"),
          ("min_delay_margin", "delay_margin_s", "delay margin", "s"),
          ("max_peak_sensitivity", "peak_sensitivity", "peak sensitivity Ms", ""),
          ("min_disk_margin", "disk_margin", "disk margin", ""),
          ("min_damping", "zeta", "damping", ""))
"""The [requirements] keys judged at the schedule's worst frozen point, with their figures."""


class ScheduleCheck:
    """What ``levtune check`` judges of a config with [schedule]: the frozen points (breakpoints
    and midpoints) stable, every loop requirement at its worst point, the config's
    [[simulate.scenario]] run with the scheduled controller (``run``, which the simulation
    requirements use too), and those runs off both end stops."""

    def __init__(self, config) -> None:
        from levtune.schedule.analysis import analyse_schedule

        self.config = config
        self.analysis = analyse_schedule(config)
        self._runs: dict[str, tuple] = {}

    def run(self, key: str, scenario):
        """(inputs, metrics) of ``scenario`` with the scheduled controller (cached by key)."""
        if key not in self._runs:
            from levtune.schedule.simulate import scenario_run

            self._runs[key] = scenario_run(self.config, self.analysis, scenario, key)
        return self._runs[key]

    def findings(self, req) -> list[Finding]:
        from levtune.envelope.run import ZONES

        f = self.analysis.frozen
        n, k = f.gap.size, len(self.analysis.table.points)
        scope = f"{n} schedule points, {k} breakpoints and the midpoints"
        unstable = ~f.figures.stable
        out: list[Finding] = []
        if unstable.any():
            i = int(np.flatnonzero(unstable)[0])
            message = f"{int(unstable.sum())} of {scope} not stable as run: first at {_where(f, i)}"
        else:
            message = f"all {scope} stable as run"
        out.append(("schedule", "schedule", not unstable.any(), int(unstable.sum()), 0, "", "equal", message))
        texts = {"deg": lambda v: f"{v:.1f}°", "dB": lambda v: f"{v:.2f} dB", "s": lambda v: f"{v * 1e3:.4g} ms",
                 "": lambda v: f"{v:.3g}"}
        for name, figure, label, unit in JUDGED:
            required = getattr(req, name)
            value, i = f.worst(figure)
            if name == "max_peak_sensitivity":
                from levtune.loop.figures import iso14839_zone

                zone = iso14839_zone(value) if np.isfinite(value) else "D"
                allowed = ZONES.index(zone) <= ZONES.index(req.max_iso14839_zone)
                out.append(("max_iso14839_zone", "ISO 14839-3 zone over the schedule", allowed, zone,
                            req.max_iso14839_zone, "", "<=", f"ISO 14839-3 zone {zone} (Ms {value:.3g}) at "
                            f"{_where(f, i)} (worst of {scope}), required ≤ zone {req.max_iso14839_zone}"))
            if required is None:
                continue
            relation = "<=" if name.startswith("max_") else ">="
            ok = bool(value <= required if relation == "<=" else value >= required) and not np.isnan(value)
            shown = "n/a (unstable)" if np.isnan(value) else texts[unit](value)
            out.append((name, f"{label} over the schedule", ok, value, required, unit, relation,
                        f"{label} {shown} at {_where(f, i)} (worst of {scope}), required "
                        f"{'≤' if relation == '<=' else '≥'} {texts[unit](required)}"))
        out.extend(self._stop_findings())
        out.extend(self._rate_findings())
        return out

    def _rate_findings(self) -> list[Finding]:
        """Each ramp of [[simulate.scenario]] and max_rate slow against the loop (``rate_check``):
        faster, the frozen-point analysis no longer covers the moving schedule."""
        from levtune.schedule.simulate import SLOW, rate_check

        s = self.config.schedule
        scenarios = self.config.simulate.scenario if self.config.simulate is not None else []
        rates = [("schedule.max_rate", s.max_rate)] + [(sc.label, sc.rate) for sc in scenarios
                                                         if sc.kind == "ramp" and sc.rate is not None]
        checks = [(name, rate_check(self.analysis, rate)) for name, rate in rates]
        fast = [(name, r) for name, r in checks if not r.slow]
        worst = max((r for _, r in checks), key=lambda r: r.ratio)
        text = "; ".join(f"{name} {r.rate * 1e3:.3g} mm/s: {r.ratio:.3g}" for name, r in checks)
        message = (f"scheduling variable slow against the loop (rate x max |d ln p/dx| / crossover <= {SLOW:g}): "
                   f"{text}" if not fast else f"TOO FAST for the schedule (ratio above {SLOW:g}): {text}")
        return [("schedule", "scheduling rate", not fast, worst.ratio, SLOW, "", "<=", message)]

    def _stop_findings(self) -> list[Finding]:
        """The config's scenarios with the scheduled controller: none may touch an end stop."""
        scenarios = self.config.simulate.scenario if self.config.simulate is not None else []
        if not scenarios:
            return []
        hits, lines = 0, []
        for n, scenario in enumerate(scenarios):
            inp, m = self.run(f"simulate.scenario.{n}", scenario)
            contacts = int(m.contacts[0])
            hits += contacts > 0
            lines.append(f"{scenario.label}: {contacts} stop contacts, clamped {m.saturation_time[0] * 1e3:.3g} ms")
        message = ("scheduled controller on the nonlinear plant: " + "; ".join(lines))
        return [("schedule", "scheduled scenarios off the end stops", hits == 0, hits, 0, "", "equal", message)]


def _where(f, i: int) -> str:
    kind = "breakpoint" if f.at_breakpoint[i] else "midpoint"
    load = "" if f.payload is None else f", payload {f.payload[i]:.3g} kg"
    return f"gap {f.gap[i] * 1e3:.4g} mm{load} ({kind})"


def render_header(design, *, config_name: str, settings, failing: tuple[tuple[str, str], ...] = ()):
    """The header ``levtune export-header`` writes (and ``check --headers`` compares): with
    [schedule] the scheduled controller's (``schedule.header``; refused, unless --force, for a
    config that fails a requirement, as the fixed header is), else ``firmware.header.render``."""
    from levtune.firmware import header

    config = design.config
    if config.schedule is None:
        return header.render(design, config_name=config_name, settings=settings, failing=failing)
    from levtune.schedule import header as scheduled
    from levtune.schedule.simulate import scheduled_controller

    scheduled.check_settings(settings)
    sched = scheduled_controller(config)
    if config.schedule.over == "settled-gap":
        check_settled(config, sched, settings)
    warnings: list[str] = []
    if failing:
        if not settings.force:
            raise ConfigError(header.refusal_message(failing), key=failing[0][0])
        warnings += [f"FORCED EXPORT: fails {key}: {finding}" for key, finding in failing]
    return scheduled.render(sched, config, config_name=config_name, settings=settings,
                            warnings=tuple(warnings), forced=bool(failing))


def check_settled(config, sched, settings) -> None:
    """ConfigError naming the key where a header over the settled gap cannot be written: fixed
    point (the integer schedule carries the current PI and the gap law only), or a zero-current
    K_r that moves over the breakpoints ([tune]: the header runs the integrator unscheduled)."""
    from levtune.schedule.controller import held_block

    if settings.fixed is not None:
        key = "export.fixed" if config.export is not None and config.export.fixed == settings.fixed else "--fixed"
        raise ConfigError(f'over = "settled-gap" exports in float32 only: the {settings.fixed} integer schedule '
                          "is made and verified for the current PI and the gap law, not for the zero-current "
                          "integrator or the zero-power feedback", key=key)
    if "zero_current" in sched.blocks and held_block(sched, "zero_current") is None:
        raise ConfigError('over = "settled-gap": the tuned zero-current integrator (K_r or its clamp) moves over '
                          "the breakpoints; the header runs one K_r for the whole table (leave zero_current.gain "
                          "out of [tune])", key="zero_current.gain")
