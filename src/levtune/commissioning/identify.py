"""The plant behind a measured frequency response: weighted nonlinear least squares on the
complex response of model (c), the controllers held as designed (``levtune identify``).

Measurements (``WHATS``): the sensitivity and the loop gain at the gap sensor (the batch
engine's polynomials of model (c) with the trial plant), the plant y/u at the command and the
current loop i/i_ref (``frf.parts_response`` of the loop with the trial values,
``identified_loop``); each frees what it determines (``DETERMINES``). A logged time response is
fitted by ``log_identify`` with the same solver and intervals (``fit``).

Free parameters (``PARAMETERS``) change the plant the designed controllers run on
(``loop.batch.PlantBatch``: moving mass, k_i, k_x, coil L and R, which set the current loop's
bandwidth, the gap and current sensors' gain factors, which scale the gap loop's and the current
loop's gain) and the gap measurement's extra delay (``LoopParts.gap_age``, read between samples).
Positive parameters are fitted as x = ln(p / p0) (k_x as ln(k_x / k_x0), its sign kept), the
delay as x = extra delay / T [samples] >= 0.

The residual of point i is w_i (H_i - M_i(x)) / |M_i(x0)|, real and imaginary parts (relative to
the nominal model, so that every frequency counts alike; w_i the coherence weight of
``frf.compare``), minimised by scipy.optimize.least_squares (trust region reflective); then once
more from that solution x1 relative to |M_i(x1)|, the fitted model (iteratively reweighted least
squares, one pass): a measurement's relative errors then weigh alike where the plant differs much
from the nominal one (near a moved resonance |M(x0)| and |M(x1)| differ severalfold), and the
intervals below hold (without it, 20 noisy synthetic fits of the thesis PD rig gave the delay's
errors 3.2 times the spread its intervals claimed). The rms before is relative to the nominal. The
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
WHATS = ("sensitivity", "loop", "plant", "current-loop")
"""The measurements identify fits: the sensitivity and loop gain at the gap sensor (model (c)'s
polynomials in the batch engine), the plant at the command and the current loop
(``frf.parts_response`` of the loop with the parameters changed)."""
DETERMINES = {
    "sensitivity": PARAMETERS, "loop": PARAMETERS,
    "plant": ("mass", "k_i", "k_x", "inductance", "resistance", "gap_sensor", "delay"),
    "current-loop": ("mass", "k_i", "k_x", "inductance", "resistance"),
}
"""What each measurement can determine. The plant y/u holds no controller but the current loop's
PI (the current sensor's gain factor is no LoopParts field there); the current loop's response
i/i_ref holds neither sensor's gain nor the gap delay, and mass, k_i and k_x only through the
motional voltage k_i x' (weakly: they come out with wide intervals)."""
DEFAULT_FREE_OF = {"sensitivity": DEFAULT_FREE, "loop": DEFAULT_FREE, "plant": DEFAULT_FREE,
                   "current-loop": ("inductance", "resistance")}
"""The default ``--free`` of each measurement."""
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
    covariance: np.ndarray | None = None
    """of the fitted x (ln(p/p0); the delay in samples), s^2 (J^T J)^+, in ``estimates``' order"""


def free_parameters(text: str | None, what: str = "sensitivity") -> tuple[str, ...]:
    """The names of ``--free`` ("k_i,k_x,delay"), each known, given once and one that the
    measurement ``what`` determines (``DETERMINES``; default ``DEFAULT_FREE_OF``)."""
    if what not in WHATS:
        raise ConfigError(f"--what {what!r}: identify fits {', '.join(WHATS)}", key="--what")
    names = tuple(n.strip() for n in text.split(",")) if text else DEFAULT_FREE_OF[what]
    for name in names:
        if name not in PARAMETERS:
            raise ConfigError(f"unknown parameter {name!r}; free parameters: {', '.join(PARAMETERS)}", key="--free")
        if name not in DETERMINES[what]:
            raise ConfigError(f"a {what} measurement does not determine {name!r}; it determines "
                              f"{', '.join(DETERMINES[what])}", key="--free")
    if len(set(names)) != len(names):
        raise ConfigError("names a parameter twice", key="--free")
    return names


def _nominal(parts, name: str) -> float:
    if name in ("gap_sensor", "current_sensor"):
        return 1.0
    if name == "delay":
        return 0.0
    return float(getattr(parts, name))


def parameter_values(parts, names, x) -> dict[str, float]:
    """The parameters of one row x (module docstring's x) by name, SI (the delay in s)."""
    return {name: float(v * parts.dt if name == "delay" else _nominal(parts, name) * np.exp(v))
            for name, v in zip(names, x)}


def _parts_model(parts, names, what: str, omega: np.ndarray):
    """``_model`` of a plant or current-loop measurement: ``frf.parts_response`` of the loop
    with each row's parameters (``identified_loop``), the plant's times the gap sensor's gain."""
    from levtune.commissioning.frf import parts_response

    def respond(x: np.ndarray) -> np.ndarray:
        out = np.empty((x.shape[0], omega.size), dtype=complex)
        for row, values in enumerate(x):
            p = parameter_values(parts, names, values)
            gain = p.pop("gap_sensor", 1.0)
            out[row] = gain * parts_response(identified_loop(parts, p), what).evaluate(omega)
        return out

    return respond


def _model(parts, names, what: str, omega: np.ndarray):
    """x (P, n) -> the model's responses (P, N) at ``omega`` with the parameters of each row."""
    from levtune.loop.batch import PlantBatch, loop_polynomials

    if what in ("plant", "current-loop"):
        return _parts_model(parts, names, what, omega)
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
    from levtune.commissioning.frf import check_band, model_response

    free_parameters(",".join(free), what)  # each one the measurement determines
    parts = design.loop_parts
    check_band(data, model_response(design, what))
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

    def residual_over(scale):
        def residual(x):
            error = w * (data.response - respond(np.asarray(x)[None, :])[0]) / scale
            return np.concatenate([error.real, error.imag])
        return residual

    first = fit(residual_over(scale), parts, free, what, int(omega.size))
    # relative to the fitted model's magnitude (one reweighting): relative errors of the
    # measurement then weigh alike wherever the plant differs from the nominal one
    x1 = np.array([e.value / parts.dt if e.name == "delay" else np.log(e.value / e.nominal) for e in first.estimates])
    with np.errstate(all="ignore"):
        fitted = np.abs(respond(x1[None, :])[0])
    if not np.all(np.isfinite(fitted) & (fitted > 0)):
        return first
    second = fit(residual_over(fitted), parts, free, what, int(omega.size), start=x1)
    return replace(second, rms_before=first.rms_before)


def fit(residual, parts, free: tuple[str, ...], what: str, points: int, start=None) -> Identification:
    """Minimise ``residual`` (x -> real vector) over the free parameters' x (module docstring:
    bounds ln 20 either way, the delay 0 to 10 samples, started half a sample in), with the 95 %
    intervals and the unidentifiable combinations; ``parts`` gives the nominal values."""
    from scipy.optimize import least_squares  # type: ignore[import-untyped]

    def safe(x):
        out = residual(x)
        return np.where(np.isfinite(out), out, 1e10)  # a plant float64 cannot carry: far from any fit

    x0 = np.zeros(len(free))
    lower = np.array([0.0 if n == "delay" else -np.log(20.0) for n in free])
    upper = np.array([10.0 if n == "delay" else np.log(20.0) for n in free])
    # the delay starts half a sample in: on its bound, the reflective trust region's scaling
    # (Coleman and Li) would hold it there
    if start is None:
        start = np.where(np.array(free) == "delay", 0.5, x0)
    else:
        start = np.clip(start, lower, upper)
    with np.errstate(all="ignore"):
        solution = least_squares(safe, start, bounds=(lower, upper), x_scale=1.0, method="trf")
        r0 = safe(x0)
    r = solution.fun
    J = solution.jac
    dof = max(r.size - len(free), 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    half = Z95 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    estimates = []
    for i, name in enumerate(free):
        nominal = _nominal(parts, name)
        x, h = solution.x[i], half[i]
        if name == "delay":
            value, low, high = (v * parts.dt for v in (x, x - h, x + h))
        else:
            value, low, high = (nominal * np.exp(v) for v in (x, x - h, x + h))
            low, high = min(low, high), max(low, high)
        estimates.append(Estimate(name, nominal, float(value), float(low), float(high)))
    return Identification(what, tuple(estimates), unidentifiable(J, free), float(np.sqrt(np.mean(r0 ** 2))),
                          float(np.sqrt(np.mean(r ** 2))), points, str(solution.message), cov)


PLANT_FIELDS = ("mass", "k_i", "k_x", "inductance", "resistance")
"""The free parameters that are fields of ``LoopParts`` (and of its ``CascadeGains``)."""


def identified_loop(parts, estimates):
    """``parts`` (loop.assembly.LoopParts) with the identified values of ``estimates`` (Estimates,
    or a dict name -> value): the plant fields (``PLANT_FIELDS``, in the cascade's gains too) and
    the delay as ``gap_age``; the loop an independent tool can rebuild from levtune's blocks.
    ValueError for a sensor gain factor, which no LoopParts field carries."""
    found = dict(estimates) if isinstance(estimates, dict) else {e.name: e.value for e in estimates}
    odd = sorted(set(found) - set(PLANT_FIELDS) - {"delay"})
    if odd:
        raise ValueError(f"{', '.join(odd)}: no LoopParts field carries a sensor gain factor")
    plant = {k: v for k, v in found.items() if k in PLANT_FIELDS}
    changes: dict = dict(plant)
    if parts.cascade is not None and plant:
        changes["cascade"] = replace(parts.cascade, **plant)
    if found.get("delay"):
        base = parts.gap_age if parts.gap_age is not None else float(parts.gap_delay)
        changes["gap_age"] = base + found["delay"] / parts.dt
    return replace(parts, **changes)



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


__all__ = ["DEFAULT_FREE", "fit", "Estimate", "Identification", "PARAMETERS", "PLANT_FIELDS", "WHATS", "free_parameters",
           "identified_loop", "identify", "unidentifiable"]
