"""Independent checks of ``levtune identify`` on the round trip's measurement
(test_identify_round_trip): a rational fit by other means (Levy's linear least squares with
Sanathanan-Koerner iterations, evaluated by ``scipy.signal.freqz``) gives the identified
model's response within their uncertainties (prediction bands: parameters and residual scatter), and python-control's interconnection of levtune's
blocks with the identified parameters gives it to 1e-9."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_identify_round_trip import PAPER, measure_rig
from test_iso_sensitivity import control_sensitivity

from levtune.commissioning.identify import _model, identified_loop, identify

pytestmark = pytest.mark.numeric

ORDER = 8
"""Numerator and denominator degree in z^-1 of the rational fit."""
SK_ITERATIONS = 10


def levy_fit(omega_dt: np.ndarray, h: np.ndarray, order: int = ORDER):
    """H(z) = B(z^-1)/A(z^-1), a_0 = 1, from B - H A = 0 at z = e^(j omega T) by linear least
    squares relative to |H| (Levy 1959), reweighted by 1/|A| of the previous pass (Sanathanan and
    Koerner 1963). Returns (b, a, covariance of (b, a_1..), the rows at the solution)."""
    z = np.exp(-1j * np.outer(omega_dt, np.arange(order + 1)))
    weight = 1.0 / np.abs(h)
    for _ in range(SK_ITERATIONS):
        rows = np.hstack([z, -h[:, None] * z[:, 1:]]) * weight[:, None]
        A = np.vstack([rows.real, rows.imag])
        y = np.concatenate([(h * weight).real, (h * weight).imag])
        theta = np.linalg.lstsq(A, y, rcond=None)[0]
        a = np.concatenate([[1.0], theta[order + 1:]])
        weight = 1.0 / (np.abs(h) * np.abs(z @ a))
    r = A @ theta - y
    covariance = (r @ r) / (y.size - theta.size) * np.linalg.inv(A.T @ A)
    return theta[:order + 1], a, covariance, z


def response_sigma(b, a, covariance, z, h_fit) -> np.ndarray:
    """The fit's response standard deviation per point (linearised in b and a), |dH| [-]."""
    den = z @ a
    g = np.hstack([z / den[:, None], -(h_fit / den)[:, None] * z[:, 1:]])
    return np.sqrt(np.einsum("ij,jk,ik->i", g.real, covariance, g.real)
                   + np.einsum("ij,jk,ik->i", g.imag, covariance, g.imag))


@pytest.fixture(scope="module")
def identified():
    d, data = measure_rig(PAPER, "paper")
    names = ("k_i", "k_x", "delay")
    r = identify(d, data, "sensitivity", names)
    dt = d.loop_parts.dt
    x = np.array([e.value / dt if e.name == "delay" else math.log(e.value / e.nominal) for e in r.estimates])
    return d, data, r, names, x


@pytest.mark.slow
def test_a_scipy_signal_rational_fit_gives_the_identified_response(identified):
    from scipy.signal import freqz
    from scipy.stats import norm

    d, data, r, names, x = identified
    omega = 2 * np.pi * data.frequency_hz
    respond = _model(d.loop_parts, names, "sensitivity", omega)
    ours = respond(x[None, :])[0]
    # the identified response's own standard deviation from its parameters' covariance
    step = 1e-6
    grad = np.stack([(respond((x + step * e)[None, :])[0] - ours) / step for e in np.eye(x.size)], axis=1)
    ours_sigma = np.sqrt(np.einsum("ij,jk,ik->i", grad.real, r.covariance, grad.real)
                         + np.einsum("ij,jk,ik->i", grad.imag, r.covariance, grad.imag))
    b, a, covariance, z = levy_fit(omega * d.loop_parts.dt, data.response)
    theirs = freqz(b, a, worN=omega * d.loop_parts.dt)[1]
    # each response's uncertainty at a point: its parameters' (linearised) and the scatter of the
    # measurement about it (the fit's rms relative residual), the prediction band: the simulated
    # rig's deterministic errors (float32 reads, the transient) are no white noise, so that both
    # fits' parameter intervals alone are narrower than their disagreement
    theirs_scatter = np.sqrt(np.mean(np.abs(data.response / theirs - 1.0) ** 2)) * np.abs(theirs)
    ours_scatter = np.sqrt(np.mean(np.abs(data.response / ours - 1.0) ** 2)) * np.abs(ours)
    sigma = np.sqrt(response_sigma(b, a, covariance, z, theirs) ** 2 + theirs_scatter ** 2 + ours_sigma ** 2
                    + ours_scatter ** 2)
    # simultaneous 95 % over the N points (Bonferroni: each at 1 - 0.05/N; 3.02 sigma for 20)
    z95 = norm.ppf(1.0 - 0.025 / omega.size)
    assert np.all(np.abs(theirs - ours) <= z95 * sigma), np.max(np.abs(theirs - ours) / sigma)
    assert np.max(np.abs(theirs / ours - 1.0)) < 5e-5


def test_python_control_rebuilds_the_identified_loop(identified):
    d, data, r, names, x = identified
    loop = identified_loop(d.loop_parts, r.estimates)
    theirs, dt = control_sensitivity(SimpleNamespace(loop_parts=loop))
    f = np.geomspace(0.5, 499.0, 200)
    ours = _model(d.loop_parts, names, "sensitivity", 2 * np.pi * f)(x[None, :])[0]
    np.testing.assert_allclose(ours, theirs(np.exp(2j * np.pi * f * dt)).ravel(), rtol=1e-9)
