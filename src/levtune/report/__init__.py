"""Tables, JSON and plots. ``design_json``, ``design_tables`` and ``design_verdict`` render a
design of any kind: the oscillator-PID cascade (``pid_cascade``) or the CDM designs
(``cdm_designs``: CDM cascade, state feedback, zero power)."""

from __future__ import annotations

from levtune.report.format import eng, jsonable


def _renderer(d):
    if d.kind == "paper-cascade":
        from levtune.report import pid_cascade

        return pid_cascade
    from levtune.report import cdm_designs

    return cdm_designs


def design_json(d) -> dict:
    """``levtune design --json``: one object, SI units, NaN and infinities as null (with
    [sensorless], its "sensorless" object: levtune.report.sensorless)."""
    from levtune.pipeline.defaults import defaults_json

    out = _renderer(d).design_json(d)
    out["voltage"] = None if d.voltage is None else d.voltage.as_json()
    out["default_requirements"] = defaults_json()
    if d.config.sensorless is not None:
        from levtune.report.sensorless import sensorless_json

        out["sensorless"] = sensorless_json(d)
    if d.excitation is not None:
        from levtune.report.excitation import excitation_json

        out.update(excitation_json(d))
    return out


def design_tables(d) -> list:
    """The rich tables of ``levtune design`` (with [sensorless], its tables last)."""
    tables = _renderer(d).design_tables(d)
    if d.config.sensorless is not None:
        from levtune.report.sensorless import sensorless_tables

        tables += sensorless_tables(d)
    if d.excitation is not None:
        from levtune.report.excitation import excitation_tables

        tables += excitation_tables(d)
    return tables


def design_verdict(d) -> str:
    """The verdict under the tables (model (c) as run decides), the DC link's voltage reserve
    (pipeline.headroom) and the default requirements it is all judged against (those of
    ``levtune check``), one line each."""
    from levtune.pipeline.defaults import defaults_text
    from levtune.pipeline.headroom import percent

    lines = [_renderer(d).design_verdict(d)]
    if d.voltage is not None:
        lines.append(f"voltage reserve {percent(d.voltage.reserve)}: {d.voltage.text()}")
    lines.append(f"levtune's default requirements: {defaults_text()}")
    return "\n".join(lines)


__all__ = ["design_json", "design_tables", "design_verdict", "eng", "jsonable"]
