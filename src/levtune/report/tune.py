"""``levtune tune``'s output: the free parameters before and after, every requirement's worst case
over the judged points with its margin to the limit, the objective and the yield; JSON; plots."""

from __future__ import annotations

import math

import numpy as np

from levtune.config import Config, Requirements
from levtune.envelope.run import FIGURES
from levtune.tuning.search import Candidate, TuneResult, TuneRun

GOALS = tuple((key, figure, label, unit, kind) for figure, label, unit, kind, key in FIGURES) + (
    ("min_bandwidth_separation", "bandwidth_separation", "bandwidth separation", "", "min"),)
"""(requirement key, worst-case figure, label, unit, "min" (figure >= limit) or "max"): the
envelope's judged figures (``envelope.run.FIGURES``) and the bandwidth separation a tune demands."""
TIME_GOALS = (
    ("min_voltage_reserve", "voltage_reserve", "voltage reserve (step, nonlinear plant)", "%", "min"),
    ("max_step_current", "step_current", "gap step peak |i| (nonlinear plant)", "A", "max"),
    ("max_overshoot", "overshoot", "overshoot ([[simulate.scenario]])", "%", "max"),
    ("max_settling_time", "settling_time", "2 % settling time ([[simulate.scenario]])", "s", "max"),
    ("max_energy", "energy", "energy ([[simulate.scenario]])", "J", "max"),
    ("lift_off", "lift_off", "lift-off settles", "", "min"),
)
"""The time-domain goals (tuning.timedomain) as rows: (requirement key, TimeDomain.measured key,
label, unit, kind); a row shows where its figure was measured."""
OBJECTIVE_FIGURE = {"peak_sensitivity": ("peak_sensitivity", "worst-case Ms (minimised)"),
                    "phase_margin": ("phase_margin_deg", "worst-case phase margin (maximised)"),
                    "disk_margin": ("disk_margin", "worst-case disk margin (maximised)"),
                    "disturbance_rejection": ("disturbance_iae", "IAE of the gap after a step force of 10 % of "
                                              "the weight, nominal point [m s] (minimised)"),
                    "gap_noise": ("gap_noise_std", "gap noise std from [sensors] noise, nominal point [m] "
                                  "(minimised)")}


def limits(config: Config) -> dict[str, float | None]:
    """Each goal's limit: the [requirements] value (or its default), the zone's Ms limit where
    max_peak_sensitivity_iso is not set (the zone is that of the Ms at the gap sensor), the tune's
    default bandwidth separation."""
    from levtune.loop.figures import ISO_14839_ZONES
    from levtune.tuning.judge import DEFAULT_SEPARATION

    req = config.requirements or Requirements()
    out: dict[str, float | None] = {key: getattr(req, key) for key, *_ in GOALS}
    if out["max_peak_sensitivity_iso"] is None:
        out["max_peak_sensitivity_iso"] = dict(ISO_14839_ZONES).get(req.max_iso14839_zone)
    if out["min_bandwidth_separation"] is None:
        out["min_bandwidth_separation"] = DEFAULT_SEPARATION
    from levtune.simulation.requirements import step_limits
    from levtune.tuning.timedomain import reserve_goal

    out["min_voltage_reserve"] = reserve_goal(req)
    out["max_step_current"] = max(abs(v) for v in step_limits(config, req))
    for key in ("max_overshoot", "max_settling_time", "max_energy"):
        out[key] = getattr(req, key)
    out["lift_off"] = 1.0 if req.lift_off else None
    return out


def _text(value: float | None, unit: str) -> str:
    if value is None or not math.isfinite(value):
        return "-" if value is None or math.isnan(value) else ("inf" if value > 0 else "-inf")
    if unit == "s":
        return f"{value * 1e3:.3g} ms"
    if unit in ("deg", "dB"):
        return f"{value:.1f} {unit}"
    if unit == "%":
        return f"{100 * value:.3g} %"
    if unit in ("A", "J"):
        return f"{value:.3g} {unit}"
    return f"{value:.3g}"


def _margin(value: float, limit: float | None, kind: str) -> float:
    """How far the figure lies inside its limit, as a share of the limit (negative: violated);
    NaN without a limit or a finite figure (nothing to show)."""
    if limit is None or value is None or not math.isfinite(value):
        return math.nan
    scale = abs(limit) if limit else 1.0
    return (value - limit) / scale if kind == "min" else (limit - value) / scale


def print_tables(console, config: Config, result: TuneResult, checked=None) -> None:
    """The before/after tables; ``checked``: levtune check's results on the tuned config."""
    from rich.markup import escape
    from rich.table import Table

    if result.proof:
        console.print(f"[red]no controller can meet the requirements:[/red] {escape(result.proof)}")
        return
    run = result.best
    if run is None:
        console.print("[red]no design could be made at any offered sample time[/red]")
        for r in result.runs:
            console.print(f"  {r.sample_times}: {r.refused}")
        return
    params = Table(title="free parameters (closed-form design -> tuned)", title_justify="left")
    for col in ("key", "before", "after", "bounds", ""):
        params.add_column(col)
    assert run.before is not None and run.after is not None
    for p in result.parameters:
        after = run.after.values[p.key]
        at_bound = "at bound" if math.isclose(after, p.low, rel_tol=1e-3) or math.isclose(after, p.high, rel_tol=1e-3) else ""
        params.add_row(p.key, f"{run.before.values[p.key]:.4g}", f"{after:.4g}", f"[{p.low:.4g}, {p.high:.4g}]", at_bound)
    for key, value in run.sample_times.items():
        params.add_row(key, "", f"{value:.4g}", "offered", "")
    console.print(params)
    goals = Table(title=f"requirements as run, worst case over {_where(config)}", title_justify="left")
    for col in ("requirement", "limit", "before", "after", "margin after", ""):
        goals.add_column(col)
    lim = limits(config)
    for key, figure, label, unit, kind in GOALS:
        limit = lim[key]
        after = run.after.worst.get(figure, math.nan)
        active = run.after.shortfall.get(key, 0.0) > 0 or (limit is not None and abs(_margin(after, limit, kind)) < 0.02)
        sign = ">=" if kind == "min" else "<="
        goals.add_row(label, f"{sign} {_text(limit, unit)}" if limit is not None else "(not set)",
                      _text(run.before.worst.get(figure, math.nan), unit), _text(after, unit),
                      f"{100 * _margin(after, limit, kind):+.0f} %" if limit is not None and math.isfinite(_margin(after, limit, kind)) else "",
                      "active" if active and limit is not None else "")
    for key, figure, label, unit, kind in TIME_GOALS:
        limit = lim[key]
        after = run.after.measured.get(figure, math.nan)
        if figure not in run.after.measured:
            continue
        short = max(run.after.shortfall.get(k, 0.0) for k in ((key, "step_gap") if figure == "step_current" else (key,)))
        margin = _margin(after, limit, kind)
        sign = ">=" if kind == "min" else "<="
        shown = (lambda v: "yes" if v == 1.0 else "no") if key == "lift_off" else (lambda v: _text(v, unit))
        goals.add_row(label, "required" if key == "lift_off" else f"{sign} {_text(limit, unit)}",
                      shown(run.before.measured.get(figure, math.nan)), shown(after),
                      f"{100 * margin:+.0f} %" if key != "lift_off" and math.isfinite(margin) else "",
                      "missed" if short > 0 else ("active" if math.isfinite(margin) and abs(margin) < 0.02 else ""))
    console.print(goals)
    figure, label = OBJECTIVE_FIGURE[result.objective]
    console.print(f"objective: {label}: {_text(run.before.worst[figure], '')} -> {_text(run.after.worst[figure], '')}")
    if math.isfinite(run.after.yield_share):
        req = config.requirements or Requirements()
        console.print(f"yield on fresh Monte Carlo samples (share meeting every requirement): "
                      f"{run.before.yield_share:.1%} -> {run.after.yield_share:.1%} (min_yield {req.min_yield:.0%})")
    if len(result.runs) > 1:
        times = Table(title="each offered sample time", title_justify="left")
        for col in ("sample times", "feasible", "objective", "binding"):
            times.add_column(col)
        for r in result.runs:
            if r.after is None:
                times.add_row(_times(r), "no design", "", r.refused)
            else:
                times.add_row(_times(r), "yes" if r.after.feasible else "no",
                              _text(r.after.worst[figure], ""), r.after.binding)
        console.print(times)
    if result.feasible:
        console.print(f"[green]every requirement holds[/green] ({run.loops} candidate loops judged)")
    else:
        console.print(f"[red]no design within the bounds meets every requirement[/red]: the best compromise is "
                      f"shown; binding: {run.after.binding} ({run.loops} candidate loops judged). "
                      + escape(options_hint(result)))
        if result.options:
            console.print(options_table(result, run, figure))
    if checked is not None:
        failing = [r for r in checked if r.status != "pass"]
        if not failing:
            console.print(f"[green]levtune check passes the tuned config[/green]: all {len(checked)} checks "
                          "(the step, scenarios and voltage reserve on the nonlinear plant too)")
        else:
            console.print(f"[red]levtune check fails the tuned config[/red] on {len(failing)} of {len(checked)} checks:")
            for r in failing:
                console.print(f"  {r.key}: {r.message}", markup=False, highlight=False)


def options_table(result: TuneResult, run: TuneRun, figure: str):
    """Each structural option's short re-tune (tuning.options) beside the best compromise."""
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="structural options (each a short re-tune from the best compromise)", title_justify="left")
    for col in ("option", "change", "feasible", "binding", "violation", "objective"):
        table.add_column(col)
    assert run.after is not None
    table.add_row("(as tuned)", "", "no", run.after.binding, f"{run.after.violation:.3g}",
                  _text(run.after.worst.get(figure, math.nan), ""))
    for o in result.options:
        after = o.run.after if o.run is not None else None
        if after is None:
            table.add_row(o.name, escape(o.change), "n/a", escape(o.refused), "", "")
        else:
            table.add_row(o.name, escape(o.change), "yes" if after.feasible else "no", after.binding or "-",
                          f"{after.violation:.3g}", _text(after.worst.get(figure, math.nan), ""))
    return table


def options_hint(result: TuneResult) -> str:
    """What would change the outcome: the structural options."""
    hints = ["a faster gap sample time ([tune.bounds] \"gap_loop.sample_time\" = [...] offers periods)",
             "wider [tune.bounds]", "the observer ([observer]) or a shorter derivative filter"]
    if result.bound is not None:
        hints.append(f"(the delay bound alone allows Ms down to {result.bound.peak_sensitivity:.3g})")
    b = result.sensitivity_bound
    if b is not None:
        hints.append(f"(Bode's sensitivity integral: Ms >= {b.peak_sensitivity:.3g} at {b.dt * 1e3:g} ms"
                     + ("" if b.proof else ", for the current loop as configured") + ")")
    return "Options: " + "; ".join(hints)


def _times(run: TuneRun) -> str:
    return ", ".join(f"{k} {v * 1e3:g} ms" for k, v in run.sample_times.items()) or "as configured"


def _where(config: Config) -> str:
    return "the envelope's grid and the nominal point" if config.envelope is not None else "the nominal point"


def _candidate_json(c: Candidate | None):
    if c is None:
        return None
    return {"values": c.values, "feasible": c.feasible, "violation": c.violation, "binding": c.binding or None,
            "objective": c.objective, "worst": c.worst, "time_domain": c.measured,
            "shortfall": {k: v for k, v in c.shortfall.items() if v > 0},
            "yield": None if math.isnan(c.yield_share) else c.yield_share}


def as_json(config: Config, result: TuneResult, checked=None) -> dict:
    """The tune as one JSON object (SI units; non-finite numbers as null by ``clean``);
    ``checked``: levtune check's results on the tuned config."""
    run = result.best
    return clean({
        "check": None if checked is None else {
            "passed": all(r.status == "pass" for r in checked), "checks": len(checked),
            "failures": [{"key": r.key, "status": r.status, "message": r.message}
                         for r in checked if r.status != "pass"]},
        "objective": result.objective,
        "feasible": result.feasible,
        "proof": result.proof or None,
        "delay_bound": None if result.bound is None else {"pole": result.bound.pole, "delay": result.bound.delay,
                                                          "min_peak_sensitivity": result.bound.peak_sensitivity},
        "sensitivity_bound": None if result.sensitivity_bound is None else {
            "unstable_poles_abs": [abs(z) for z in result.sensitivity_bound.poles],
            "sample_time": result.sensitivity_bound.dt, "proof": result.sensitivity_bound.proof,
            "min_peak_sensitivity": result.sensitivity_bound.peak_sensitivity},
        "parameters": [{"key": p.key, "low": p.low, "high": p.high} for p in result.parameters],
        "limits": limits(config),
        "before": _candidate_json(run.before) if run else None,
        "after": _candidate_json(run.after) if run else None,
        "sample_times": run.sample_times if run else None,
        "options": [{"option": o.name, "change": o.change or None, "refused": o.refused or None,
                     "after": _candidate_json(o.run.after) if o.run is not None else None} for o in result.options],
        "runs": [{"sample_times": r.sample_times, "refused": r.refused or None, "loops": r.loops,
                  "added_points": r.added_points, "time_domain_rounds": r.time_domain_rounds,
                  "envelope_rounds": r.envelope_rounds, "monte_carlo_rounds": r.monte_carlo_rounds,
                  "after": _candidate_json(r.after),
                  "history": [list(h) for h in r.history]} for r in result.runs],
    })


def clean(value):
    """JSON-safe: NaN and infinities as null, numpy scalars as floats."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def plot(config: Config, result: TuneResult, path) -> None:
    """The search per generation (the best feasible objective; the best candidate's violation,
    marked by the requirement binding it: the worst constraint), and of the nominal loop as run
    before and after: |S| and the Bode plot of L (magnitude and phase)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = result.best
    assert run is not None and run.before is not None and run.after is not None
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    (ax_obj, ax_s), (ax_mag, ax_phase) = axes
    _plot_history(ax_obj, run.history, OBJECTIVE_FIGURE[result.objective][1])
    for label, w, gain in _loop_gains(config, run):
        f = w / (2 * np.pi)
        ax_s.semilogx(f, 20 * np.log10(np.abs(1.0 / (1.0 + gain))), label=label)
        ax_mag.semilogx(f, 20 * np.log10(np.abs(gain)), label=label)
        ax_phase.semilogx(f, np.degrees(np.unwrap(np.angle(gain))), label=label)
    for ax, ylabel in ((ax_s, "|S| [dB]"), (ax_mag, "|L| [dB]"), (ax_phase, "arg L [deg]")):
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(ylabel + " (nominal, as run)")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.axhline(0.0, color="k", lw=0.5)
    ax_phase.axhline(-180.0, color="k", lw=0.5)
    fig.tight_layout()
    fig.savefig(str(path))
    plt.close(fig)


def _plot_history(ax, history, title: str) -> None:
    """Objective and violation per generation on two axes; the violation's points coloured by
    the requirement that binds the best candidate of that generation."""
    ax.set_xlabel("generation")
    ax.set_title(title)
    if not history:
        return
    gens = np.array([h[0] for h in history], dtype=float)
    ax.plot(gens, [h[1] for h in history], color="C0", label="best feasible objective")
    ax.set_ylabel("objective")
    ax2 = ax.twinx()
    ax2.set_ylabel("violation of the best (worst constraint)")
    violation = np.array([h[2] for h in history], dtype=float)
    bindings = [h[3] if len(h) > 3 else "" for h in history]
    for n, name in enumerate(dict.fromkeys(b for b in bindings if b)):
        at = np.array([b == name for b in bindings])
        ax2.plot(gens[at], violation[at], "o", ms=3, color=f"C{n + 1}", label=name)
    if any(bindings):
        ax2.legend(loc="upper right", fontsize="small")
    ax.legend(loc="upper left", fontsize="small")


def _loop_gains(config: Config, run: TuneRun):
    """(label, w [rad/s], L(e^{jw dt})) of the nominal loop as run before and after, up to Nyquist."""
    from levtune.loop import assembly
    from levtune.pipeline.parts import assemble
    from levtune.tuning.parameters import with_values

    assert run.after is not None
    for label, values in (("before", None), ("after", {**run.sample_times, **run.after.values})):
        c = config if values is None else with_values(config, values)
        model = assembly.as_run_model(assemble(c).loop)
        w = np.geomspace(0.5, np.pi / model.dt * 0.999, 800)
        yield label, w, model.loop_gain(w)
