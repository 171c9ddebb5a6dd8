"""``levtune identify``'s output: the estimates with their 95 % intervals, the poorly determined
combinations, the residual before and after; the same as JSON."""

from __future__ import annotations

from levtune.report.format import eng, jsonable

UNITS = {"mass": "kg", "k_i": "N/A", "k_x": "N/m", "inductance": "H", "resistance": "Ω", "gap_sensor": "",
         "current_sensor": "", "delay": "s"}


def _value(name: str, value: float) -> str:
    return eng(value, UNITS[name], 5) if UNITS[name] else f"{value:.5g}"


def combination_text(weights: dict[str, float]) -> str:
    """"0.58 ln mass + 0.58 ln k_i + 0.57 ln k_x" (delay in samples)."""
    return " ".join(f"{'+' if w >= 0 else '-'} {abs(w):.2f} {'delay/T' if n == 'delay' else 'ln ' + n}"
                    for n, w in weights.items()).lstrip("+ ")


def print_report(console, data, r) -> None:
    from rich.table import Table

    for line in data.choices:
        console.print(f"read {data.file}: {line}", soft_wrap=True, highlight=False, markup=False)
    t = Table(title=f"Identified from the measured {r.what} (model (c), controllers as designed)",
              title_justify="left")
    for name in ("parameter", "nominal", "identified", "95 % interval", "change"):
        t.add_column(name, justify="left" if name == "parameter" else "right")
    for e in r.estimates:
        change = f"{100 * (e.value / e.nominal - 1):+.2f} %" if e.nominal else "—"
        t.add_row(e.name, _value(e.name, e.nominal), _value(e.name, e.value),
                  f"[{_value(e.name, e.low)}, {_value(e.name, e.high)}]", change)
    console.print(t)
    console.print(f"relative residual (rms, {r.points} points): {r.rms_before:.4g} at the nominal plant, "
                  f"{r.rms_after:.4g} identified ({r.status})", soft_wrap=True, highlight=False, markup=False)
    for ratio, weights in r.unidentifiable:
        console.print(f"poorly determined: {combination_text(weights)} (singular value {ratio:.2g} of the "
                      "largest): the measurement barely constrains this combination, so the intervals above are "
                      "wide along it", soft_wrap=True, highlight=False, markup=False)


def as_json(data, r, written: dict, skipped: list) -> dict:
    return jsonable({
        "file": data.file, "what": r.what, "read": list(data.choices), "points": r.points,
        "estimates": [{"name": e.name, "nominal": e.nominal, "value": e.value, "low_95": e.low, "high_95": e.high}
                      for e in r.estimates],
        "poorly_determined": [{"singular_value_ratio": ratio, "combination": weights}
                              for ratio, weights in r.unidentifiable],
        "rms_residual_nominal": r.rms_before, "rms_residual_identified": r.rms_after, "solver": r.status,
        "config_keys": written, "not_written": skipped,
    })
