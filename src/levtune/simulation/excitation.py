"""``levtune simulate --excite``: the [excitation] measurement on the nonlinear plant as run, and
the frequency response estimated from it as the rig's software would (docs/excitation.md).

The run: the loop at rest at the operating point, the set point held, the configured sensor
noise, the excitation (``firmware.excitation``, the header's float32 sequence) added at its
injection point every gap-loop sample (``simulation.scalar``). The settle samples are dropped.
From the gap-loop samples of the rest, u the input and y the output of the quantity measured:

- injection "gap_sensor": u = e, y = the gap the controllers read (the sensor's reading + e):
  the sensitivity S = y/u of ISO 14839-3 (dimensionless);
- injection "current_command": u = the total current command (the controller's + e), y = the gap
  measurement: the plant P = y/u [m/A] the gap controller drives (current loop, coil and mass,
  the hold's sample of delay), measured in closed loop as S_yu/S_uu.

Multisine: the DFT of each whole period at the excited lines, Y_k and U_k averaged over the
periods, H_k = mean(Y_k)/mean(U_k); the coherence over the P periods
|sum_p conj(U_pk) Y_pk|^2 / (sum_p |U_pk|^2 sum_p |Y_pk|^2) (1 for a single period).
Log chirp: H1 = S_uy/S_uu (Welch cross- and auto-spectra, ``scipy.signal.csd``, Hann windows of
2/f_min rounded up to a power of two, half overlap) and the magnitude-squared coherence, at the
Welch frequencies inside [f_min, f_max], over the sweep with half a segment before it (from the
settle time, as far as it reaches) and after it (the response run on), so that the windows weigh
every part of the sweep alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.firmware import excitation as fw
from levtune.simulation import engine, linear, scenarios
from levtune.synthesis.excitation import Chirp, Multisine


@dataclass(frozen=True)
class FRF:
    """A measured frequency response: frequency [Hz] ascending, response (complex), coherence [-]."""

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray

    @property
    def magnitude_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """The phase unwrapped along the frequency [deg]."""
        return np.degrees(np.unwrap(np.angle(self.response)))


@dataclass(frozen=True)
class Measurement:
    """The run (scenarios.Inputs, traces.Traces) and what was estimated from it."""

    inputs: scenarios.Inputs
    traces: object
    signal: Multisine | Chirp
    frf: FRF
    u: np.ndarray
    y: np.ndarray


def segment(s: Chirp) -> int:
    """Welch segment of the chirp's estimate [samples]: 2/f_min rounded up to a power of two, at
    most the sweep."""
    return min(1 << int(np.ceil(np.log2(2.0 / (s.f_min * s.dt)))), s.measure_samples)


def run_samples(signal: Multisine | Chirp) -> int:
    """Gap-loop samples simulated: the measurement, and after a chirp half a Welch segment of
    its response (the segments then cover the whole sweep alike)."""
    return signal.samples + (segment(signal) // 2 if isinstance(signal, Chirp) else 0)


def inputs(design, signal: Multisine | Chirp, injection: str) -> scenarios.Inputs:
    """The measurement as simulation inputs: the set point held at x0, no payload or force, the
    excitation's float32 sequence per gap-loop sample."""
    op = design.operating_point
    m = linear.oversampling(design)
    samples = run_samples(signal)
    fast = samples * m
    if fast > scenarios.MAX_SAMPLES:
        from levtune.errors import ConfigError

        raise ConfigError(f"the measurement is {fast} fast samples; levtune simulates at most "
                          f"{scenarios.MAX_SAMPLES:.0e}: shorten it or raise f_min", key="excitation.settle_time")
    low, high = design.config.actuator.gap_range
    zeros = np.zeros(fast)
    return scenarios.Inputs(name="excitation", kind="excitation", dt=linear.fast_dt(design),
                            gap_ref=np.full(fast, op.gap), payload=zeros, force=zeros, start_gap=op.gap,
                            start_current=op.bias_current, event=0.0, settle_from=signal.settle_samples * signal.dt,
                            target=op.gap, travel=0.0, stops=(float(low), float(high)), key="excitation",
                            excitation=fw.sequence(fw.plan(signal), samples), injection=injection)


def measured_signals(traces, inp: scenarios.Inputs, oversampling: int, settle: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, y) per gap-loop sample from sample ``settle`` on (module docstring)."""
    read = traces.gap_meas[0, ::oversampling].astype(float)  # what the gap-loop controllers read
    assert inp.excitation is not None
    if inp.injection == "gap_sensor":
        u, y = inp.excitation.astype(float), read
    else:
        u, y = traces.command[0, ::oversampling].astype(float), read
    return u[settle:], y[settle:]


def multisine_frf(u: np.ndarray, y: np.ndarray, s: Multisine) -> FRF:
    """H_k and the coherence over the periods at the lines (module docstring)."""
    def lines(x):  # the DFT of each period at the lines: periods x lines
        return np.fft.rfft(x[:s.periods * s.period].reshape(s.periods, s.period), axis=1)[:, s.harmonics]

    u_p, y_p = lines(u), lines(y)
    response = y_p.mean(axis=0) / u_p.mean(axis=0)
    if s.periods > 1:
        coherence = (np.abs((np.conj(u_p) * y_p).sum(axis=0)) ** 2
                     / ((np.abs(u_p) ** 2).sum(axis=0) * (np.abs(y_p) ** 2).sum(axis=0)))
    else:
        coherence = np.ones(s.harmonics.size)
    return FRF(s.frequencies, response, coherence)


def chirp_frf(u: np.ndarray, y: np.ndarray, s: Chirp) -> FRF:
    """H1 = S_uy/S_uu and the coherence at the Welch frequencies in the band (module docstring)."""
    from scipy import signal as sp  # type: ignore[import-untyped]

    fs, length = 1.0 / s.dt, segment(s)
    f, s_uy = sp.csd(u, y, fs=fs, nperseg=length)
    _, s_uu = sp.welch(u, fs=fs, nperseg=length)
    _, coherence = sp.coherence(u, y, fs=fs, nperseg=length)
    band = (f >= s.f_min) & (f <= s.f_max)
    return FRF(f[band], s_uy[band] / s_uu[band], coherence[band])


def measure(design, options: engine.Options, progress=None) -> Measurement:
    """Run the config's [excitation] on the nonlinear plant of ``design`` and estimate the FRF."""
    from levtune.firmware.excitation import signal_of_config
    from levtune.simulation import plant_table

    cfg = design.config
    signal = signal_of_config(cfg)
    table = plant_table.design_table(design)
    inp = inputs(design, signal, cfg.excitation.injection)
    traces = engine.simulate(design, table, inp, options, progress=progress)
    start = signal.settle_samples
    if isinstance(signal, Chirp):  # half a segment before the sweep too, where the settle time has it
        start = max(start - segment(signal) // 2, 0)
    u, y = measured_signals(traces, inp, linear.oversampling(design), start)
    frf = multisine_frf(u, y, signal) if isinstance(signal, Multisine) else chirp_frf(u, y, signal)
    return Measurement(inp, traces, signal, frf, u, y)


def frf_csv(frf: FRF) -> str:
    """The canonical FRF CSV that ``levtune frf`` reads (commissioning.frf_data.frf_text):
    frequency_hz, magnitude_db, phase_deg (unwrapped), coherence, ascending."""
    from levtune.commissioning.frf_data import frf_text

    response = 10.0 ** (np.asarray(frf.magnitude_db) / 20.0) * np.exp(1j * np.radians(frf.phase_deg))
    return frf_text(frf.frequency, response, np.clip(frf.coherence, 0.0, 1.0))
