"""The excitation's predicted amplitudes: how far the measurement of [excitation] drives every
signal of the loop as run, and whether it stays linear (docs/excitation.md).

From the as-run loop seen from the injection point (``loop.excitation``), in steady state:

- multisine: the periodic response exactly, y[n] = a sum_k |H(f_k)| sin(2 pi (h_k n + p_k)/N
  + arg H(f_k)) over one period, and its peak max_n |y[n]| (the lines' phases matter: the
  bound a sum_k |H(f_k)| is reached by equal phases only);
- log chirp: A max |H(f)| over the band (the sweep is slow against the loop's modes: at each
  instant the response is that of a sine of the instantaneous frequency).

Each peak is compared with its limit: the gap with the band max_gap_deviation around x0
(default: the distance to the nearer end stop), the coil current and a current command with
drive.current_limits (the clamp), the voltage command (the current loop's at every one of its
samples: ``loop.excitation.inner_with_voltage_phases``) with +-V_dc. A
signal past its limit is a warning (the measurement would not be linear: a clamp, a saturated
bridge or a carrier on its stop), with the amplitude that would reach the limit exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.config.excitation import excitation_dt
from levtune.loop.excitation import injection_loop
from levtune.synthesis.excitation import Chirp, Multisine, signal_of

SETTLE_TIME_CONSTANTS = 5.0
"""Time constants of the slowest closed-loop mode the settle time should hold (its transient
then is below e^-5 = 0.7 % of where it started)."""
CHIRP_GRID = 600
"""Log-spaced frequencies at which the chirp's peak response is sought in [f_min, f_max]."""


@dataclass(frozen=True)
class Peak:
    """One signal's predicted peak deviation ``peak`` [unit] from its operating value ``at``,
    against ``limits`` (low, high) of the absolute value [unit], or a band +-limit (gap)."""

    name: str
    label: str
    unit: str
    at: float
    peak: float
    limits: tuple[float, float]

    @property
    def room(self) -> float:
        """How far the signal may deviate before a limit [unit]."""
        return min(self.at - self.limits[0], self.limits[1] - self.at)

    @property
    def within(self) -> bool:
        return bool(self.peak <= self.room)


@dataclass(frozen=True)
class ExcitationPrediction:
    """The designed signal and the predicted peaks (gap, current, voltage, command);
    max_amplitude: the amplitude at which the first signal reaches its limit."""

    signal: Multisine | Chirp
    kind: str
    injection: str
    unit: str
    peaks: tuple[Peak, ...]
    slowest: float = float("nan")
    """time constant of the slowest closed-loop mode as run [s] (NaN: not known)"""

    @property
    def settle_time(self) -> float:
        """The time discarded before the measurement [s] (whole periods of a multisine)."""
        return self.signal.settle_samples * self.signal.dt

    @property
    def amplitude(self) -> float:
        return self.signal.amplitude

    @property
    def max_amplitude(self) -> float:
        return min(self.amplitude * p.room / p.peak for p in self.peaks if p.peak > 0)

    def warnings(self) -> list[str]:
        out = []
        if self.settle_time < SETTLE_TIME_CONSTANTS * self.slowest:
            out.append(f"excitation: the measurement starts {self.settle_time:.3g} s after the signal, "
                       f"{self.settle_time / self.slowest:.2g} time constants of the slowest closed-loop mode "
                       f"as run ({self.slowest:.3g} s): its transient is not over and biases the lowest "
                       f"frequencies; give settle_time >= {SETTLE_TIME_CONSTANTS * self.slowest:.3g} s")
        for p in self.peaks:
            if not p.within:
                out.append(f"excitation: the {p.label} would reach {_value(p.at, p.peak, p.unit)} during the "
                           f"measurement, past its limit {_limit(p)} (as-run linear loop, steady state): the "
                           f"measurement is not linear there; an amplitude up to {self.max_amplitude:.3g} "
                           f"{self.unit} keeps every signal inside")
        return out


def _value(at: float, peak: float, unit: str) -> str:
    return f"{at:.4g} +- {peak:.3g} {unit}"


def _limit(p: Peak) -> str:
    if p.name == "gap":
        return f"+-{p.room:.3g} m around x0 (excitation.max_gap_deviation)"
    return f"[{p.limits[0]:.4g}, {p.limits[1]:.4g}] {p.unit}"


def peak_response(signal: Multisine | Chirp, response) -> float:
    """The steady-state peak of the response to ``signal`` of a channel with frequency response
    ``response(omega)`` (module docstring)."""
    if isinstance(signal, Multisine):
        h = response(2.0 * np.pi * signal.frequencies)
        n = np.arange(signal.period)
        y = np.zeros(signal.period)
        for hk, pk, gain in zip(signal.harmonics, signal.phases, h):
            y += abs(gain) * np.sin(2.0 * np.pi * ((hk * n + pk) % signal.period) / signal.period + np.angle(gain))
        return float(signal.line_amplitude * np.abs(y).max())
    f = np.geomspace(signal.f_min, signal.f_max, CHIRP_GRID)
    return float(signal.amplitude * np.abs(response(2.0 * np.pi * f)).max())


def voltage_peak(signal: Multisine | Chirp, loop) -> float:
    """The peak coil voltage command [V]: the current loop's at every current-loop sample of a
    cascade (its steps at each gap sample included), the state feedback's own command otherwise."""
    phases = loop.voltage_phases or ("command",)
    return max(peak_response(signal, lambda w, name=name: loop.response(name, w)) for name in phases)


def predict(config, parts, op, poles=None) -> ExcitationPrediction | None:
    """The prediction for a config's [excitation] on its as-run loop ``parts`` (assembly.LoopParts)
    at the operating point ``op``; ``poles``: the as-run closed-loop poles [1/s] (the slowest
    mode's time constant against the settle time); None without the section."""
    e = config.excitation
    dt = excitation_dt(config)
    if e is None or dt is None:
        return None
    signal = signal_of(e, dt)
    loop = injection_loop(parts, e.injection)
    low, high = config.actuator.gap_range
    band = e.max_gap_deviation if e.max_gap_deviation is not None else min(op.gap - low, high - op.gap)
    i_limits = tuple(config.drive.current_limits)
    v_limits = (-config.drive.dc_link, config.drive.dc_link)
    v0 = op.resistance * op.bias_current

    peaks = [Peak("gap", "air gap", "m", op.gap, peak_response(signal, lambda w: loop.response("gap", w)),
                  (op.gap - band, op.gap + band)),
             Peak("current", "coil current", "A", op.bias_current,
                  peak_response(signal, lambda w: loop.response("current", w)), i_limits),
             Peak("voltage", "coil voltage", "V", v0, voltage_peak(signal, loop), v_limits)]
    command = peak_response(signal, lambda w: loop.response("command", w))
    if loop.command_kind == "current":
        peaks.append(Peak("command", "controller output (current command)", "A", op.bias_current, command,
                          i_limits))
    else:
        peaks.append(Peak("command", "controller output (voltage command)", "V", v0, command, v_limits))
    if e.injection == "current_command":
        total = peak_response(signal, lambda w: loop.response("total", w))
        peaks.append(Peak("total", "command + excitation", "A", op.bias_current, total, i_limits))
    unit = "m" if e.injection == "gap_sensor" else "A"
    slowest = float("nan")
    if poles is not None and np.size(poles):
        slowest = float(1.0 / np.abs(np.real(poles)).min())
    return ExcitationPrediction(signal=signal, kind=e.signal, injection=e.injection, unit=unit, peaks=tuple(peaks),
                                slowest=slowest)
