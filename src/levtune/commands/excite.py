"""``levtune simulate CONFIG --excite [-o MEASURED.csv]``: the [excitation] measurement on the
nonlinear plant as run (simulation.excitation), the FRF it measures beside model (c)'s, the
simulated peaks beside the predicted ones, and the FRF written in the canonical CSV."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from levtune.errors import ConfigError

COHERENT = 0.9
"""Coherence from which a measured frequency counts in the comparison with the model."""
SHOWN_ROWS = 12
OFF_POINT = 0.01
"""Relative distance of the measured mean gap from x0 above which the output says so."""
"""Rows of the FRF table printed (the CSV has every frequency)."""


@dataclass(frozen=True)
class Excited:
    """The design, the measurement and model (c)'s response at the measured frequencies."""

    design: Any
    measurement: Any
    model: np.ndarray

    def deviation(self) -> tuple[float, float]:
        """Largest |measured - model| in magnitude [dB] and phase [deg] where coherence >= COHERENT."""
        frf = self.measurement.frf
        keep = frf.coherence >= COHERENT
        if not keep.any():
            return float("nan"), float("nan")
        ratio = frf.response[keep] / self.model[keep]
        return float(np.abs(20 * np.log10(np.abs(ratio))).max()), float(np.abs(np.degrees(np.angle(ratio))).max())

    def mean_gap(self) -> float:
        """The mean gap over the measurement [m]."""
        m = self.measurement
        return float(m.traces.gap[0, round(m.inputs.settle_from / m.inputs.dt):].mean())

    def notes(self) -> list[str]:
        """Where the carrier was measured, when that is not the operating point the model is linearised at."""
        x0, gap = self.design.operating_point.gap, self.mean_gap()
        if abs(gap - x0) <= OFF_POINT * x0:
            return []
        return [f"the carrier sits at {gap * 1e3:.4g} mm during the measurement, not at x0 = {x0 * 1e3:.4g} mm (the "
                "operating point is no equilibrium of the loop as run, or a zero-current loop moves it): the measured "
                "response is the loop linearised there, model (c) beside it is linearised at x0"]

    def simulated_peaks(self) -> dict[str, float]:
        """The peak deviation of gap, current, voltage and command over the measurement, each from
        its mean there (the zero-current loop may move the operating point)."""
        m = self.measurement
        start = round(m.inputs.settle_from / m.inputs.dt)
        out = {}
        command = m.traces.command if np.isfinite(m.traces.command).all() else m.traces.voltage  # state feedback
        for name, trace in (("gap", m.traces.gap), ("current", m.traces.current), ("voltage", m.traces.voltage),
                            ("command", command)):
            x = np.asarray(trace[0, start:], dtype=float)
            out[name] = float(np.abs(x - x.mean()).max()) if np.isfinite(x).all() else float("nan")
        out["saturated_s"] = float(m.traces.saturated[0, start:].sum() * m.inputs.dt)
        return out


CONFLICTS = ("--step", "--ramp", "--payload", "--force", "--lift-off", "--duration", "--resistance-step",
             "--monte-carlo", "--csv", "--decimate", "--plot", "--scheduler")


def check_options(excite: bool, output: str | None, given: dict[str, bool], plant: Path | None = None) -> None:
    """ConfigError naming the option: -o or --plant without --excite, --excite with a scenario option."""
    if output is not None and not excite:
        raise ConfigError("writes the FRF that --excite measures: give --excite with it", key="--output")
    if plant is not None and not excite:
        raise ConfigError("names the actuator --excite measures: give --excite with it", key="--plant")
    if excite:
        for option in CONFLICTS:
            if given.get(option):
                raise ConfigError("--excite runs the [excitation] measurement alone; run the scenarios without "
                                  "--excite", key=option)


def excite(config, options, progress=None, plant=None) -> Excited:
    """Design ``config``, run its [excitation] measurement (on the actuator of the Config
    ``plant`` under ``config``'s controllers, where given), and model (c)'s response beside it."""
    from levtune.config import required
    from levtune.loop.excitation import injection_loop, measured_quantity
    from levtune.pipeline.run import design
    from levtune.simulation import excitation as sx

    if config.excitation is None:
        raise ConfigError("the config has no [excitation] section for --excite: add one with signal, f_min, f_max "
                          "and amplitude (docs/excitation.md)", key="excitation")
    d = design(config)
    table = None
    if plant is not None:
        from levtune.simulation.plant_table import design_table

        table = design_table(d, plant)
    measurement = sx.measure(d, options, progress, table)
    loop = injection_loop(required(d.loop_parts, "gap_loop"), config.excitation.injection)
    return Excited(d, measurement, measured_quantity(loop, 2 * np.pi * measurement.frf.frequency))


def result_json(x: Excited) -> dict:
    from levtune.report.format import jsonable

    frf = x.measurement.frf
    e = x.design.excitation
    mag, phase = x.deviation()
    return jsonable({
        "signal": x.design.config.excitation.signal, "injection": x.design.config.excitation.injection,
        "measured": {"frequency_hz": frf.frequency.tolist(), "magnitude_db": frf.magnitude_db.tolist(),
                     "phase_deg": frf.phase_deg.tolist(), "coherence": frf.coherence.tolist()},
        "model_c": {"magnitude_db": (20 * np.log10(np.abs(x.model))).tolist(),
                    "phase_deg": np.degrees(np.unwrap(np.angle(x.model))).tolist()},
        "deviation": {"magnitude_db": mag, "phase_deg": phase, "coherence_at_least": COHERENT},
        "simulated_peaks": x.simulated_peaks(), "mean_gap": x.mean_gap(), "notes": x.notes(),
        "predicted_peaks": {} if e is None else {p.name: p.peak for p in e.peaks},
    })


def tables(x: Excited) -> list:
    from rich.table import Table

    from levtune.report.format import eng

    frf, model = x.measurement.frf, x.model
    cfg = x.design.config.excitation
    what = "sensitivity S (controller input / e)" if cfg.injection == "gap_sensor" else \
        "plant P (gap measurement / total current command) [dB re 1 m/A]"
    mag, phase = x.deviation()
    t = Table(title=f"Measured {what}, {cfg.signal} at the {cfg.injection.replace('_', ' ')}, nonlinear plant as "
              f"run; model (c) beside it", title_justify="left",
              caption=f"largest deviation where coherence >= {COHERENT}: {mag:.3g} dB, {phase:.3g} deg")
    for name in ("frequency", "measured dB", "model dB", "measured deg", "model deg", "coherence"):
        t.add_column(name, justify="right")
    model_phase = np.degrees(np.unwrap(np.angle(model)))
    step = max(1, int(np.ceil(frf.frequency.size / SHOWN_ROWS)))
    for k in range(0, frf.frequency.size, step):
        t.add_row(eng(frf.frequency[k], "Hz"), f"{frf.magnitude_db[k]:.2f}", f"{20 * np.log10(abs(model[k])):.2f}",
                  f"{frf.phase_deg[k]:.1f}", f"{model_phase[k]:.1f}", f"{frf.coherence[k]:.3f}")
    peaks = Table(title="Peak deviations during the measurement: simulated (nonlinear, with the configured noise) "
                  "and predicted (linear, steady state)", title_justify="left")
    for name in ("signal", "simulated", "predicted"):
        peaks.add_column(name, justify="right" if name != "signal" else "left")
    simulated = x.simulated_peaks()
    e = x.design.excitation
    for p in () if e is None else e.peaks:
        if p.name in simulated:
            peaks.add_row(p.label, eng(simulated[p.name], p.unit), eng(p.peak, p.unit))
    peaks.caption = f"time clamped after the settle time: {eng(simulated['saturated_s'], 's')}"
    return [t, peaks]


def run(config_path: Path, *, output: str | None, pwm: str = "averaged", noise: bool = True, seed: int = 0,
        json: bool = False, engine: str = "auto", progress: bool | None = None, plant: Path | None = None) -> None:
    """``levtune simulate CONFIG --excite``: measure, print the comparison, write the FRF CSV."""
    from levtune.commands.console import console, echo, note, warn
    from levtune.commands.simulate import Stages
    from levtune.config import load_config
    from levtune.errors import in_file
    from levtune.files import check_output_path, write_atomic
    from levtune.simulation import excitation as sx
    from levtune.simulation.traces import Options

    out_path = None if output is None else check_output_path(output, "--output", example="measured.csv",
                                                             inputs=(config_path,) + ((plant,) if plant else ()))
    cfg = load_config(config_path)
    plant_cfg = None
    if plant is not None:
        from levtune.config import with_actuator
        from levtune.files import read_text

        plant_cfg = with_actuator(read_text(config_path), read_text(plant), file=str(config_path),
                                  plant_file=str(plant))
    options = Options(pwm=pwm, noise=noise, seed=seed, engine=engine)
    with Stages(progress) as stages:
        with in_file(config_path):
            samples = 0 if cfg.excitation is None else _fast_samples(cfg)
            bar = stages.stage("simulating the excitation", samples, samples * 4e-5)
            x = excite(cfg, options, bar, plant_cfg)
    if plant is not None:
        note(f"measured on the actuator of {plant} under the controllers designed from {config_path}")
    if out_path is not None:
        write_atomic(out_path, sx.frf_csv(x.measurement.frf))
    if json:
        import json as json_module

        echo(json_module.dumps(result_json(x), indent=2, allow_nan=False))
    else:
        terminal = console()
        for table in tables(x):
            terminal.print(table)
    if out_path is not None:
        echo(f"wrote {out_path}", err=True)
    for message in x.notes():
        note(message)
    for message in () if x.design.excitation is None else x.design.excitation.warnings():
        warn(message)


def _fast_samples(cfg) -> int:
    from levtune.firmware.excitation import measurement_samples

    return measurement_samples(cfg) * cfg.oversampling
