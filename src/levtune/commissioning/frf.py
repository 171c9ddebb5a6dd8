"""A measured frequency response held against model (c), the loop as run, at the measured
frequencies (``levtune frf``; docs/frf.md draws each measurement).

What is measured (``WHATS``), each from the model's blocks (``loop.assembly.as_run_blocks``):

- sensitivity: an injection d added to the gap sensor's signal, S = (measurement + d)/d
  (ISO 14839-3), from the loop broken at the sensor (``assembly.sensor_break``);
- loop: the same injection, L = -(measurement before the summing point)/(signal after it), so
  that S = 1/(1 + L);
- plant: the gap measurement over the total command (current command of a cascade, voltage of
  a state-feedback loop) for an injection at the command, P = y/u: the path from the command
  through the hold, the inner loop and the gap sensor, which the closed loop leaves unchanged;
- current-loop: the coil current over the current reference of a cascade's current loop at its
  own sample time (the inner loop of model (c) with the mechanics: ``cascade.inner_loop_discrete``).

The comparison: per point the measured response over the model's, in dB and degrees; points
whose coherence is below the threshold are weighted down (weight coherence / threshold: they
flag no band and set no measured Ms, and are listed); the bands of neighbouring points (of full
weight) outside the dB or degree tolerance; Ms (sensitivity, and from a measured loop gain) with
its frequency and ISO 14839-3 zone, measured against the model's at the measured frequencies
and the model's own peak; for a measured loop gain its phase margin, gain margins and
crossover from the samples (``sampled_margins``) against the same figures of the model's
response at those frequencies and the model's exact ones (the batch engine, broken at the sensor).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from levtune.commissioning.frf_data import FRFData
from levtune.errors import ConfigError

WHATS = ("sensitivity", "loop", "plant", "current-loop")
DEFAULT_TOLERANCE_DB = 3.0
"""Default magnitude tolerance [dB]: model and measurement within a factor 1.41."""
DEFAULT_TOLERANCE_DEG = 20.0
"""Default phase tolerance [deg]."""
DEFAULT_MIN_COHERENCE = 0.6
"""Coherence below which a point is weighted down (shown, but flags no band and sets no Ms)."""


@dataclass(frozen=True)
class ModelResponse:
    """The model's response of one measurement: what, where the injection enters and what is
    read (``description``), the model's sample time [s] and its response at omega [rad/s]."""

    what: str
    description: str
    dt: float
    evaluate: Callable[[np.ndarray], np.ndarray]

    @property
    def nyquist_hz(self) -> float:
        return 0.5 / self.dt


@dataclass(frozen=True)
class Peak:
    """A peak sensitivity: value, where [Hz], ISO 14839-3 zone."""

    value: float
    frequency_hz: float
    zone: str


@dataclass(frozen=True)
class Margins:
    """Phase margin [deg] at crossover [Hz]; gain margins lower and upper [dB] (NaN: no such
    crossing in the measured band)."""

    phase_margin_deg: float
    crossover_hz: float
    gain_margin_lower_db: float
    gain_margin_upper_db: float


@dataclass(frozen=True)
class Band:
    """Neighbouring points (of full weight) where model and measurement differ by more than a
    tolerance: from, to [Hz], the count, and the largest difference in dB and degrees there
    (measured over model, signed)."""

    low_hz: float
    high_hz: float
    points: int
    worst_db: float
    worst_deg: float


@dataclass(frozen=True)
class Comparison:
    """``levtune frf``'s result (module docstring); per point arrays over the measured points."""

    data: FRFData
    model: ModelResponse
    model_at: np.ndarray
    difference_db: np.ndarray
    difference_deg: np.ndarray
    weight: np.ndarray
    tolerance_db: float
    tolerance_deg: float
    min_coherence: float
    bands: tuple[Band, ...]
    low_coherence: np.ndarray
    measured_ms: Peak | None = None
    model_ms_at_points: Peak | None = None
    model_ms: Peak | None = None
    measured_margins: Margins | None = None
    model_margins_at_points: Margins | None = None
    model_margins: Margins | None = None


def _sensor_polynomials(loop_parts):
    """The polynomials of model (c) broken at the gap sensor (those ``design`` analyses)."""
    from levtune.loop.assembly import as_run_model

    return as_run_model(loop_parts).polynomials.at_sensor()


def model_response(design, what: str) -> ModelResponse:
    """The model (c) response ``what`` (module docstring) of ``design`` (pipeline.results.Design)."""
    from levtune.loop.analysis import open_loop
    from levtune.loop.assembly import as_run_blocks, with_gap_sensor, GAP_SENSOR_INPUT
    from levtune.loop.lti import frequency_response_function

    parts = design.loop_parts
    if what in ("sensitivity", "loop"):
        polys = _sensor_polynomials(parts)
        if what == "sensitivity":
            return ModelResponse(what, "S = (gap measurement + d)/d, d added to the gap sensor's signal "
                                 "(ISO 14839-3)", polys.dt, lambda w: 1.0 / polys.one_plus_loop_gain(w).ravel())
        return ModelResponse(what, "L = -(gap measurement)/(measurement + d), d added to the gap sensor's signal "
                             "(S = 1/(1 + L))", polys.dt, lambda w: polys.one_plus_loop_gain(w).ravel() - 1.0)
    if what == "plant":
        blocks, wiring, command = as_run_blocks(parts)
        if not any(GAP_SENSOR_INPUT in b.inputs for b in blocks):
            blocks, wiring = with_gap_sensor(blocks, wiring, 0)
        path = open_loop(blocks, wiring, "gap_meas", "apply.in")  # -(command -> gap measurement)
        response = frequency_response_function(path)
        unit = "current command" if command.startswith("i_") else "voltage command"
        return ModelResponse(what, f"P = y/u: gap measurement over the total {unit} {command} (d injected there)",
                             path.dt, lambda w: -response(w))
    if what == "current-loop":
        from levtune.loop.cascade import inner_loop_discrete

        if parts.cascade is None:
            raise ConfigError(f"--what current-loop: this {design.kind} design has no current loop (its "
                              "controller commands the coil voltage)", key="--what")
        inner = inner_loop_discrete(parts.cascade)
        response = frequency_response_function(inner, output=1)
        return ModelResponse(what, "coil current over current reference of the current loop (at its sample time)",
                             inner.dt, response)
    raise ConfigError(f"--what {what!r}: expected one of {', '.join(WHATS)}", key="--what")


def check_band(data: FRFData, model: ModelResponse) -> None:
    """Every measured frequency below the model's Nyquist frequency: a sampled loop's response
    above it is an alias, not a measurement of the model."""
    above = np.flatnonzero(data.frequency_hz >= model.nyquist_hz)
    if above.size:
        i = int(above[0])
        raise ConfigError(f"line {data.lines[i]}: frequency {data.frequency_hz[i]:.6g} Hz is at or above the "
                          f"{model.nyquist_hz:.6g} Hz Nyquist frequency of the {model.what} as run "
                          f"(sample time {model.dt:g} s); measure below it", file=data.file)


def peak(frequency_hz: np.ndarray, sensitivity: np.ndarray, mask: np.ndarray) -> Peak | None:
    """The largest |S| among the points ``mask`` (None where there are none)."""
    from levtune.loop.figures import iso14839_zone

    if not mask.any():
        return None
    magnitude = np.where(mask, np.abs(sensitivity), -np.inf)
    i = int(np.argmax(magnitude))
    return Peak(float(magnitude[i]), float(frequency_hz[i]), iso14839_zone(float(magnitude[i])))


def _lerp(x, t):
    return x[0] + t * (x[1] - x[0])


def sampled_margins(frequency_hz: np.ndarray, loop: np.ndarray) -> Margins:
    """Phase margin, crossover and gain margins of a loop gain known at rising frequencies,
    interpolated linearly in log frequency between neighbouring samples: gain crossovers where
    log|L| changes sign (the phase margin the smallest in magnitude, 180 deg + arg L unwrapped);
    phase crossovers where Im L changes sign with Re L < 0 on both sides, the gain factor there
    1/|L| (lower: the largest below 1, upper: the smallest above 1, as the batch engine reads
    them). NaN where the band holds no such crossing."""
    log_f, log_mag = np.log(frequency_hz), np.log(np.abs(loop))
    phase = np.unwrap(np.angle(loop))
    pm, wc = np.nan, np.nan
    for i in np.flatnonzero(np.sign(log_mag[:-1]) * np.sign(log_mag[1:]) < 0):
        t = log_mag[i] / (log_mag[i] - log_mag[i + 1])
        margin = np.degrees(np.angle(-np.exp(1j * _lerp(phase[i:i + 2], t))))
        if np.isnan(pm) or abs(margin) < abs(pm):
            pm, wc = float(margin), float(np.exp(_lerp(log_f[i:i + 2], t)))
    lower, upper = np.nan, np.nan
    imag = loop.imag
    for i in np.flatnonzero(np.sign(imag[:-1]) * np.sign(imag[1:]) < 0):
        if loop.real[i] >= 0 or loop.real[i + 1] >= 0:
            continue
        t = imag[i] / (imag[i] - imag[i + 1])
        k = float(np.exp(-_lerp(log_mag[i:i + 2], t)))
        if k < 1:
            lower = max(lower, -20 * np.log10(k)) if not np.isnan(lower) else -20 * np.log10(k)
        elif k > 1:
            upper = min(upper, 20 * np.log10(k)) if not np.isnan(upper) else 20 * np.log10(k)
    return Margins(pm, wc, float(lower), float(upper))


def bands(frequency_hz, difference_db, difference_deg, flagged) -> tuple[Band, ...]:
    """The runs of neighbouring flagged points (``Band``)."""
    out = []
    index = np.flatnonzero(flagged)
    if not index.size:
        return ()
    starts = np.concatenate([[0], np.flatnonzero(np.diff(index) > 1) + 1])
    ends = np.concatenate([starts[1:], [index.size]])
    for s, e in zip(starts, ends):
        run = index[s:e]
        j = run[np.argmax(np.abs(difference_db[run]))]
        k = run[np.argmax(np.abs(difference_deg[run]))]
        out.append(Band(float(frequency_hz[run[0]]), float(frequency_hz[run[-1]]), int(run.size),
                        float(difference_db[j]), float(difference_deg[k])))
    return tuple(out)


def compare(design, data: FRFData, what: str, tolerance_db: float = DEFAULT_TOLERANCE_DB,
            tolerance_deg: float = DEFAULT_TOLERANCE_DEG, min_coherence: float = DEFAULT_MIN_COHERENCE) -> Comparison:
    """``data`` (the measurement ``what``) against model (c) of ``design`` (module docstring)."""
    with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
        return _compare(design, data, what, tolerance_db, tolerance_deg, min_coherence)


def _compare(design, data: FRFData, what: str, tolerance_db: float, tolerance_deg: float,
             min_coherence: float) -> Comparison:
    model = model_response(design, what)
    check_band(data, model)
    omega = 2 * np.pi * data.frequency_hz
    model_at = model.evaluate(omega)
    ratio = data.response / model_at
    difference_db = 20 * np.log10(np.abs(ratio))
    difference_deg = np.degrees(np.angle(ratio))
    coherence = data.coherence if data.coherence is not None else np.ones(data.frequency_hz.size)
    weight = np.minimum(1.0, coherence / min_coherence) if min_coherence > 0 else np.ones(coherence.size)
    good = weight >= 1.0
    outside = (np.abs(difference_db) > tolerance_db) | (np.abs(difference_deg) > tolerance_deg)
    found = bands(data.frequency_hz, difference_db, difference_deg, outside & good)
    extra: dict = {}
    if what in ("sensitivity", "loop"):
        measured_s = data.response if what == "sensitivity" else 1.0 / (1.0 + data.response)
        model_s = model_at if what == "sensitivity" else 1.0 / (1.0 + model_at)
        extra["measured_ms"] = peak(data.frequency_hz, measured_s, good)
        extra["model_ms_at_points"] = peak(data.frequency_hz, model_s, good)
        a = design.closed_loop
        extra["model_ms"] = Peak(a.iso_peak_sensitivity, a.iso_peak_sensitivity_freq / (2 * np.pi), a.iso14839_zone)
    if what == "loop":
        extra["measured_margins"] = sampled_margins(data.frequency_hz[good], data.response[good])
        extra["model_margins_at_points"] = sampled_margins(data.frequency_hz[good], model_at[good])
        extra["model_margins"] = sensor_margins(design)
    return Comparison(data, model, model_at, difference_db, difference_deg, weight, tolerance_db, tolerance_deg,
                      min_coherence, found, np.flatnonzero(~good), **extra)


def sensor_margins(design) -> Margins:
    """Model (c)'s phase margin, crossover and gain margins with the loop broken at the gap
    sensor (the batch engine, ``figures.analyse_batch``, on the sensor's polynomials)."""
    from levtune.loop.figures import analyse_batch

    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        f = analyse_batch(_sensor_polynomials(design.loop_parts).take([0]), damping=False)
    return Margins(float(f.phase_margin_deg[0]), float(f.crossover[0]) / (2 * np.pi),
                   float(f.gain_margin_lower_db[0]), float(f.gain_margin_upper_db[0]))


__all__ = ["Band", "Comparison", "DEFAULT_MIN_COHERENCE", "DEFAULT_TOLERANCE_DB", "DEFAULT_TOLERANCE_DEG",
           "Margins", "ModelResponse", "Peak", "WHATS", "bands", "check_band", "compare", "model_response",
           "peak", "sampled_margins", "sensor_margins"]
