"""The measurement-noise section of levtune design (table and JSON), for any design with a
configured noise sigma (levtune.pipeline.noise; thesis 001 Sec. 4.2's noise-suppression strategy,
quantified: the loop as configured beside the same loop without observer and DOB)."""

from __future__ import annotations

from levtune.report.format import eng, jsonable

_SIGNALS = (
    ("gap", "air gap x", "m", "true gap"),
    ("gap_measured", "gap measurement", "m", "as the controllers read it"),
    ("gap_estimate", "observer x̂", "m", "thesis Fig. 4.26"),
    ("velocity_estimate", "velocity estimate", "m/s", "v̂, or backward difference"),
    ("current", "coil current", "A", ""),
    ("voltage", "voltage command", "V", ""),
)


def _std_json(s) -> dict:
    return {"stable": s.stable, **{name: getattr(s, name) for name, *_ in _SIGNALS}}


def noise_json(d) -> dict:
    """The "noise" object of ``levtune design --json`` ({} without a configured noise)."""
    n = d.noise
    if n is None:
        return {}
    return jsonable({"noise": {
        "sigma_gap": n.sigma_gap, "sigma_current": n.sigma_current, "missing": list(n.missing),
        "sources": {"gap": n.sources[0], "current": n.sources[1]},
        "gap_delay_samples": n.gap_delay, "gap_delay_s": n.gap_delay_s,
        "as_run": _std_json(n.configured),
        "without_observer_dob": None if n.without_estimators is None else _std_json(n.without_estimators),
    }})


def noise_tables(d) -> list:
    """The noise table of ``levtune design`` ([] without a configured noise)."""
    n = d.noise
    if n is None:
        return []
    from rich.table import Table

    t = Table(title="Measurement noise as run (stationary std, discrete Lyapunov)",
              title_justify="left")
    columns = [("as configured", n.configured)]
    if n.without_estimators is not None:
        columns.append(("without observer and DOB", n.without_estimators))
    t.add_column("signal")
    for title, _ in columns:
        t.add_column(title, justify="right")
    t.add_column("note")
    blank = ["" for _ in columns[1:]]
    for label, sigma, unit, source in (("σ_x per gap sample", n.sigma_gap, "m", n.sources[0]),
                                        ("σ_i per current sample", n.sigma_current, "A", n.sources[1])):
        t.add_row(label, eng(sigma, unit), *blank, f"{source} not given: 0" if source in n.missing else source)
    if n.gap_delay:
        t.add_row("gap measurement delay", eng(n.gap_delay_s, "s"), *blank, f"{n.gap_delay} gap-loop sample(s)")
    for name, label, unit, note in _SIGNALS:
        values = [getattr(s, name) for _, s in columns]
        t.add_row(label, *(_cell(s, v, unit) for (_, s), v in zip(columns, values)), note)
    return [t]


def _cell(s, value, unit: str) -> str:
    if not s.stable:
        return "unstable"
    return "—" if value != value else eng(value, unit)
