"""The excitation section of ``levtune design`` (short table and JSON) for a config with
[excitation]: the signal and the predicted peak of every signal of the loop against its limit
(levtune.pipeline.excitation)."""

from __future__ import annotations

from levtune.report.format import eng, jsonable
from levtune.synthesis.excitation import Multisine


def _signal_json(s) -> dict:
    if isinstance(s, Multisine):
        return {"period_samples": s.period, "period_s": s.period * s.dt, "lines_hz": s.frequencies.tolist(),
                "line_amplitude": s.line_amplitude, "crest_factor": s.crest_factor,
                "settle_s": s.settle_samples * s.dt, "measure_s": s.periods * s.period * s.dt}
    return {"settle_s": s.settle_samples * s.dt, "measure_s": s.measure_samples * s.dt,
            "f_min": s.f_min, "f_max": s.f_max}


def excitation_json(d) -> dict:
    """The "excitation" object of ``levtune design --json`` ({} without a prediction)."""
    e = d.excitation
    if e is None:
        return {}
    return jsonable({"excitation": {
        "signal": e.kind, "injection": e.injection, "sample_time": e.signal.dt, "amplitude": e.amplitude,
        "unit": e.unit, **_signal_json(e.signal), "max_amplitude": e.max_amplitude,
        "predicted": {p.name: {"operating": p.at, "peak": p.peak, "unit": p.unit, "limits": list(p.limits),
                               "within": p.within} for p in e.peaks},
    }})


def excitation_tables(d) -> list:
    """The excitation table of ``levtune design`` ([] without a prediction)."""
    e = d.excitation
    if e is None:
        return []
    from rich.table import Table

    s = e.signal
    if isinstance(s, Multisine):
        what = (f"multisine, {s.harmonics.size} lines {eng(s.frequencies[0], 'Hz')} to {eng(s.frequencies[-1], 'Hz')}, "
                f"period {eng(s.period * s.dt, 's')}, crest factor {s.crest_factor:.2f}")
    else:
        what = f"log chirp {eng(s.f_min, 'Hz')} to {eng(s.f_max, 'Hz')} in {eng(s.measure_samples * s.dt, 's')}"
    t = Table(title=f"Excitation at the {e.injection.replace('_', ' ')}: {what}, peak {eng(e.amplitude, e.unit)} "
              "(predicted, as run, steady state)", title_justify="left")
    for name, justify in (("signal", "left"), ("operating", "right"), ("peak deviation", "right"),
                          ("limit", "right"), ("", "left")):
        t.add_column(name, justify=justify)  # type: ignore[arg-type]
    for p in e.peaks:
        limit = f"±{eng(p.room, p.unit)}" if p.name == "gap" else f"{eng(p.limits[0], p.unit)} … {eng(p.limits[1], p.unit)}"
        t.add_row(p.label, eng(p.at, p.unit), eng(p.peak, p.unit), limit, "ok" if p.within else "PAST LIMIT")
    t.caption = f"amplitude up to {eng(e.max_amplitude, e.unit)} keeps every signal inside its limit"
    return [t]
