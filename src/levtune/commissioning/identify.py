"""The plant behind a measured frequency response: weighted nonlinear least squares on the
complex response of model (c), the controllers held as designed (``levtune identify``).

Free parameters (``PARAMETERS``) change the plant the designed controllers run on
(``loop.batch.PlantBatch``: moving mass, k_i, k_x, coil L and R, which set the current loop's
bandwidth, the gap and current sensors' gain factors, which scale the gap loop's and the current
loop's gain) and the gap measurement's extra delay (``LoopParts.gap_age``, read between samples).
Positive parameters are fitted as x = ln(p / p0) (k_x as ln(k_x / k_x0), its sign kept), the
delay as x = extra delay / T [samples] >= 0.

The residual of point i is w_i (H_i - M_i(x)) / |M_i(x0)|, real and imaginary parts (relative to
the nominal model, so that every frequency counts alike; w_i the coherence weight of
``frf.compare``), minimised by scipy.optimize.least_squares (trust region reflective). The
confidence intervals are those of the linearisation at the solution: covariance
s^2 (J^T J)^+ with s^2 = |r|^2 / (2N - n) (Gauss-Newton, e.g. Seber & Wild, Nonlinear Regression,
Sec. 5.1), 95 % as 1.96 standard deviations in x. A direction of x along which the residual does
not change (a right singular vector of J with singular value below IDENTIFIABLE_RTOL of the
largest) is reported as an unidentifiable combination (e.g. m, k_i and k_x scaled together
leave the gap dynamics unchanged but for the motional voltage).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from levtune.commissioning.frf_data import FRFData
from levtune.errors import ConfigError

PARAMETERS = ("mass", "k_i", "k_x", "inductance", "resistance", "gap_sensor", "current_sensor", "delay")
"""What ``--free`` may name."""
DEFAULT_FREE = ("k_i", "k_x", "delay")
WHATS = ("sensitivity", "loop")
"""The measurements identify fits (the ones model (c) gives as polynomials in the batch engine)."""
IDENTIFIABLE_RTOL = 1e-2
"""A singular value of the Jacobian (in x, relative units) below this share of the largest marks
a poorly determined combination of the free parameters (unidentifiable as it tends to 0)."""
Z95 = 1.959963984540054
"""The two-sided 95 % quantile of the standard normal distribution."""


@dataclass(frozen=True)
class Estimate:
    """One free parameter: name, nominal and identified value (SI; delay in s), and the 95 %
    interval (low, high)."""

    name: str
    nominal: float
    value: float
    low: float
    high: float


@dataclass(frozen=True)
class Identification:
    """The fit: estimates, unidentifiable combinations ((singular value ratio, {name: weight})),
    the rms relative residual before and after, the points and the solver's status text."""

    what: str
    estimates: tuple[Estimate, ...]
    unidentifiable: tuple[tuple[float, dict[str, float]], ...]
    rms_before: float
    rms_after: float
    points: int
    status: str


def free_parameters(text: str | None) -> tuple[str, ...]:
    """The names of ``--free`` ("k_i,k_x,delay"), each known and given once."""
    names = tuple(n.strip() for n in text.split(",")) if text else DEFAULT_FREE
    for name in names:
        if name not in PARAMETERS:
            raise ConfigError(f"unknown parameter {name!r}; free parameters: {', '.join(PARAMETERS)}", key="--free")
    if len(set(names)) != len(names):
        raise ConfigError("names a parameter twice", key="--free")
    return names


def _nominal(parts, name: str) -> float:
    if name in ("gap_sensor", "current_sensor"):
        return 1.0
    if name == "delay":
        return 0.0
    return float(getattr(parts, name))


def _model(parts, names, what: str, omega: np.ndarray):
    """x (P, n) -> the model's responses (P, N) at ``omega`` with the parameters of each row."""
    from levtune.loop.batch import PlantBatch, loop_polynomials

    nominal = {n: _nominal(parts, n) for n in PARAMETERS}
    base_age = parts.gap_age if parts.gap_age is not None else float(parts.gap_delay)

    def respond(x: np.ndarray) -> np.ndarray:
        out = np.empty((x.shape[0], omega.size), dtype=complex)
        for row, values in enumerate(x):
            p = dict(nominal)
            for name, v in zip(names, values):
                p[name] = v * parts.dt if name == "delay" else nominal[name] * np.exp(v)
            loop = parts if p["delay"] == 0 else replace(parts, gap_age=base_age + p["delay"] / parts.dt)
            plant = PlantBatch(np.array([p["mass"]]), np.array([p["k_i"]]), np.array([p["k_x"]]),
                               np.array([p["inductance"]]), np.array([p["resistance"]]),
                               np.array([p["gap_sensor"]]), np.array([p["current_sensor"]]))
            one_plus = loop_polynomials(loop, plant).at_sensor().one_plus_loop_gain(omega[:, None])[:, 0]
            out[row] = 1.0 / one_plus if what == "sensitivity" else one_plus - 1.0
        return out

    return respond


def identify(design, data: FRFData, what: str, free: tuple[str, ...] = DEFAULT_FREE,
             weight: np.ndarray | None = None) -> Identification:
    """Fit the parameters ``free`` of ``design``'s plant to ``data`` (module docstring);
    ``weight`` per point (None: 1)."""
    from scipy.optimize import least_squares  # type: ignore[import-untyped]

    if what not in WHATS:
        raise ConfigError(f"--what {what!r}: identify fits {' or '.join(WHATS)}", key="--what")
    parts = design.loop_parts
    omega = 2 * np.pi * data.frequency_hz
    respond = _model(parts, free, what, omega)
    x0 = np.zeros(len(free))
    with np.errstate(all="ignore"):
        scale = np.abs(respond(x0[None, :])[0])
    bad = np.flatnonzero(~np.isfinite(scale) | (scale == 0))
    if bad.size:
        raise ConfigError(f"line {data.lines[bad[0]]}: model (c) has no finite, nonzero {what} at "
                          f"{data.frequency_hz[bad[0]]:.6g} Hz to fit against", file=data.file)
    w = np.ones(omega.size) if weight is None else np.asarray(weight, float)
    if 2 * omega.size <= len(free):
        raise ConfigError(f"{omega.size} points cannot fix {len(free)} parameters (two numbers per point)",
                          file=data.file)

    def residual(x):
        error = w * (data.response - respond(np.asarray(x)[None, :])[0]) / scale
        out = np.concatenate([error.real, error.imag])
        return np.where(np.isfinite(out), out, 1e10)  # a plant float64 cannot carry: far from any fit

    lower = np.array([0.0 if n == "delay" else -np.log(20.0) for n in free])
    upper = np.array([10.0 if n == "delay" else np.log(20.0) for n in free])
    # the delay starts half a sample in: on its bound, the reflective trust region's scaling
    # (Coleman and Li) would hold it there
    start = np.where(np.array(free) == "delay", 0.5, x0)
    with np.errstate(all="ignore"):
        fit = least_squares(residual, start, bounds=(lower, upper), x_scale=1.0, method="trf")
        r0 = residual(x0)
    r = fit.fun
    J = fit.jac
    dof = max(r.size - len(free), 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    half = Z95 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    estimates = []
    for i, name in enumerate(free):
        nominal = _nominal(parts, name)
        if name == "delay":
            value, low, high = (v * parts.dt for v in (fit.x[i], fit.x[i] - half[i], fit.x[i] + half[i]))
        else:
            value, low, high = (nominal * np.exp(v) for v in (fit.x[i], fit.x[i] - half[i], fit.x[i] + half[i]))
            low, high = min(low, high), max(low, high)
        estimates.append(Estimate(name, nominal, float(value), float(low), float(high)))
    return Identification(what, tuple(estimates), unidentifiable(J, free), float(np.sqrt(np.mean(r0 ** 2))),
                          float(np.sqrt(np.mean(r ** 2))), int(omega.size), str(fit.message))


def unidentifiable(J: np.ndarray, names) -> tuple[tuple[float, dict[str, float]], ...]:
    """The directions of the parameters (x) that the residual cannot see: right singular vectors
    of J whose singular value is below IDENTIFIABLE_RTOL of the largest, as (ratio, {name:
    weight}) with the weights above 0.05 in magnitude."""
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    if not s.size or s[0] == 0:
        return tuple((0.0, {n: 1.0 for n in names}) for _ in names[:1])
    out = []
    for value, vector in zip(s, vt):
        if value < IDENTIFIABLE_RTOL * s[0]:
            sign = 1.0 if vector[np.argmax(np.abs(vector))] > 0 else -1.0
            out.append((float(value / s[0]), {n: float(sign * v) for n, v in zip(names, vector) if abs(v) > 0.05}))
    return tuple(out)


__all__ = ["DEFAULT_FREE", "Estimate", "Identification", "PARAMETERS", "WHATS", "free_parameters", "identify",
           "unidentifiable"]
