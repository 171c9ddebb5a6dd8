"""The excitation generator as the MCU runs it: float32, bit for bit the header's
``<prefix>excitation_step`` (``firmware.excitation_c``) and ``levtune trace --loop excitation``.

Why this form. A sine that C and Python evaluate alike cannot come from the C library (sinf
differs between newlib, glibc and TI's RTS) nor from a float32 phase that grows without bound.
So every phase is exact or kept in [0, 1):

- multisine: line k's phase index m_k[n] = (h_k n + p_k) mod N is an integer, exact in uint32
  (the header advances it by h_k and subtracts N; Python computes it from n directly: the same
  integer). It is the float32 x = m * (1/N) (m < 2^24 converts exactly; one rounded product);
- log chirp: the phase phi in cycles and its increment d are float32 states, phi = phi + d,
  then phi - 1 where phi >= 1 (exact by Sterbenz' lemma), d = d * r: the same three rounded
  operations in C and numpy, so the same floats (the sweep's frequencies carry the float32
  rounding of d and r, about 1e-7 relative per sample; the estimate reads the signal itself).

The sine of a phase x in cycles: x - 1 where x >= 0.5, then 0.5 - x above 0.25 and -0.5 - x below
-0.25 (all exact by Sterbenz), so u lies in [-1/4, 1/4]; then the odd polynomial

    sin(2 pi u) ~ u (S1 + u2 (S3 + u2 (S5 + u2 (S7 + u2 S9)))),  u2 = u u,

Horner in float32 (coefficients: a minimax fit of degree 9 on [-1/4, 1/4], rounded to float32;
error below 2.5e-7 of the amplitude, float32 rounding included). Table-free, 7 multiplies per
line; a table of one multisine period (N floats, 1 000 to 100 000 here) would need as many
words of flash and nothing else, but a chirp has no period.

Multisine: e[n] = sum_k A_line * sine(x_k) summed in line order, from n = 0 on (the settle periods
are the firmware's too). Chirp: 0 for n < settle, A * sine(phi) while the sweep runs, 0 after.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.synthesis.excitation import Chirp, Multisine

f32 = np.float32

SINE_COEFFICIENTS = tuple(f32(c) for c in (6.283185005187988, -41.34165573120117, 81.60100555419922,
                                             -76.5497817993164, 39.536705017089844))
"""S1, S3, S5, S7, S9 of the sine polynomial (module docstring)."""


@dataclass(frozen=True)
class Plan:
    """The float32 generator: kind "multisine" or "log_chirp"; for the multisine period N,
    harmonics h_k, phases p_k, inv_period float32(1/N), line_amplitude; for the chirp
    amplitude, settle, measure (samples), increment d[0] and ratio r (float32)."""

    kind: str
    dt: float
    period: int = 0
    harmonics: tuple[int, ...] = ()
    phases: tuple[int, ...] = ()
    inv_period: np.float32 = f32(0.0)
    line_amplitude: np.float32 = f32(0.0)
    amplitude: np.float32 = f32(0.0)
    settle: int = 0
    measure: int = 0
    increment: np.float32 = f32(0.0)
    ratio: np.float32 = f32(1.0)


def plan(signal: Multisine | Chirp) -> Plan:
    """The float32 generator of a designed signal (synthesis.excitation)."""
    if isinstance(signal, Multisine):
        return Plan(kind="multisine", dt=signal.dt, period=signal.period,
                    harmonics=tuple(int(h) for h in signal.harmonics), phases=tuple(int(p) for p in signal.phases),
                    inv_period=f32(1.0 / signal.period), line_amplitude=f32(signal.line_amplitude),
                    amplitude=f32(signal.amplitude))
    return Plan(kind="log_chirp", dt=signal.dt, amplitude=f32(signal.amplitude), settle=signal.settle_samples,
                measure=signal.measure_samples, increment=f32(signal.increment), ratio=f32(signal.ratio))


def signal_of_config(config) -> Multisine | Chirp:
    """The designed signal of a config's [excitation] at its gap loop's sample time; ConfigError
    without the section."""
    from levtune.config import required
    from levtune.config.excitation import excitation_dt
    from levtune.errors import ConfigError
    from levtune.synthesis.excitation import signal_of

    if config.excitation is None:
        raise ConfigError("the config has no [excitation] section: add one with signal, f_min, f_max and "
                          "amplitude (docs/excitation.md)", key="excitation")
    return signal_of(config.excitation, required(excitation_dt(config), "gap_loop.sample_time"))


def plan_of(config) -> Plan:
    """The generator of a config's [excitation] at its gap loop's sample time."""
    return plan(signal_of_config(config))


def sine(x) -> np.ndarray:
    """sin(2 pi x) of float32 phases x in [0, 1) cycles, as the header's excitation_sine does."""
    x = np.asarray(x, dtype=np.float32)
    x = np.where(x >= f32(0.5), x - f32(1.0), x)
    x = np.where(x > f32(0.25), f32(0.5) - x, x)
    x = np.where(x < f32(-0.25), f32(-0.5) - x, x)
    u2 = x * x
    s1, s3, s5, s7, s9 = SINE_COEFFICIENTS
    p = s9 * u2 + s7
    p = p * u2 + s5
    p = p * u2 + s3
    p = p * u2 + s1
    return (p * x).astype(np.float32)


def sequence(p: Plan, samples: int, start: int = 0) -> np.ndarray:
    """e[start], ..., e[start + samples - 1] (float32), what ``samples`` calls of the header's
    excitation_step return after ``start`` calls."""
    if p.kind == "multisine":
        n = np.arange(start, start + samples, dtype=np.int64)
        out = np.zeros(samples, dtype=np.float32)
        for h, ph in zip(p.harmonics, p.phases):
            m = (h * n + ph) % p.period
            out = out + p.line_amplitude * sine(m.astype(np.float32) * p.inv_period)
        return out
    return chirp_sequence(p, start + samples)[start:]


def chirp_sequence(p: Plan, samples: int) -> np.ndarray:
    """The chirp's first ``samples`` values: the phase recursion of the module docstring, sample
    by sample in float32 (each step depends on the one before)."""
    phases = np.zeros(samples, dtype=np.float32)
    on = np.zeros(samples, dtype=bool)
    phase, increment, one = f32(0.0), p.increment, f32(1.0)
    end = min(samples, p.settle + p.measure)
    for n in range(p.settle, end):
        phases[n] = phase
        phase = phase + increment
        if phase >= one:
            phase = phase - one
        increment = increment * p.ratio
    on[p.settle:end] = True
    return np.where(on, p.amplitude * sine(phases), f32(0.0)).astype(np.float32)



def measurement_samples(config) -> int:
    """Gap-loop samples of the whole measurement of a config's [excitation]: the settle and the
    measured periods of the multisine, the settle and the sweep of the chirp."""
    return signal_of_config(config).samples


def trace_csv(config) -> str:
    """``levtune trace --loop excitation``: columns n, excitation over the whole measurement, e[n]
    as the header's excitation_step returns it (the float32 in its shortest exact decimal)."""
    from levtune.firmware.reference import float32_text

    samples = measurement_samples(config)
    values = sequence(plan_of(config), samples)
    return "n,excitation\n" + "".join(f"{n},{float32_text(v)}\n" for n, v in enumerate(values))
