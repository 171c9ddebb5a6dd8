"""``levtune.analyse`` on python-control's own margin test cases (control/tests/margin_test.py:
the ``tsys`` fixture, ``tsys_zmoresystems`` and ``test_stability_margins_discrete``), against
``control.stability_margins`` and ``control.frequency_response`` computed here, not hand-typed.

Where the definitions agree (phase margin and its crossover, the gain margin python-control
picks, Ms = 1 / sm) the figures agree tightly. Where they differ on purpose it is said case by
case: levtune gives NaN margins for an unstable closed loop, both gain margins (the stable gain
interval around 1) instead of the one nearest 0 dB, and a delay margin python-control has not.
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from numeric import assert_same_roots

import levtune

pytestmark = pytest.mark.numeric

control = pytest.importorskip("control")

s = control.tf("s")

TSYS4 = (8.75 * (4 * s**2 + 0.4 * s + 1)) / ((100 * s + 1) * (s**2 + 0.22 * s + 1)) / (s**2 / 10.0**2 + 2 * 0.04 * s / 10.0 + 1)
EXAMPLE21 = 0.002 * (s + 0.02) * (s + 0.05) * (s + 5) * (s + 10) / (
    (s - 0.0005) * (s + 0.0001) * (s + 0.01) * (s + 0.2) * (s + 1) * (s + 100) ** 2)

# closed-loop stable cases of margin_test.py (tsys, tsys_zmoresystems with the tested gains K)
CONTINUOUS = {
    "tf_no_crossover": control.tf([1, 2], [1, 2, 3]),
    "tf_gain_margin_only": control.tf([1], [1, 2, 3, 4]),
    "tsys4": TSYS4,
    "first_order": 1 / (1 + s),
    "lead_above_0dB": 3 * (10 + s) / (2 + s),
    "non_minimum_phase": 0.01 * (10 - s) / (2 + s) / (1 + s),
    "type0_K0.8": 0.8 / (s + 1) ** 3,
    "type0_K2": 2 / (s + 1) ** 3,
    "type1": (s + 0.1) / s / (s + 1),
    "type2": (s + 0.1) / s**2 / (s + 1),
    "type3": (s + 0.1) * (s + 0.1) / s**3 / (s + 1),
    "example21_K1000": 1000 * EXAMPLE21,  # open-loop unstable (s - 0.0005): lower and upper margin
    "example21_K5000": 5000 * EXAMPLE21,
}

# test_stability_margins_discrete: continuous (num, den) sampled (ZOH) at dt
DISCRETE = {
    "gh-465": control.tf([2], [1, 3, 2, 0]).sample(1e-2),
    "2/(s+1)^3": control.tf([2], [1, 3, 3, 1]).sample(0.1),
    "gh-523a": control.tf([1.1 * 4 * np.pi**2], [1, 2 * 0.2 * 2 * np.pi, 4 * np.pi**2]).sample(0.05),
    "gh-523b": control.tf([5e4], [1.0, 101.0, 10101.0, 10100.0, 10000.0]).sample(1e-3),
}

STABLE = {**CONTINUOUS, **DISCRETE}

# closed loop unstable at k = 1
UNSTABLE = {
    "ss_open_loop_unstable": control.ss([[1.0, 4.0], [3.0, 2.0]], [[1.0], [-4.0]], [[1.0, 0.0]], [[0.0]]),
    "example21_K1": EXAMPLE21,
    "gh-523a_times_5": 5 * DISCRETE["gh-523a"],
}


def _all_margins(L):
    """control.stability_margins(L, returnall=True); the discrete cases fall back to its FRD method
    with a UserWarning (as margin_test.py expects)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return [np.atleast_1d(np.asarray(x, dtype=float)) for x in control.stability_margins(L, returnall=True)]


def _minimum_margins(L):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return [float(x) for x in control.stability_margins(L)]


def _rel(L):
    """Tolerance against stability_margins: its polynomial method (continuous) and levtune agree
    to about 1e-10 here; the sampled loops are z-polynomials with poles clustered at z = 1, which
    python-control evaluates through its FRD fallback and levtune through a realisation, both
    losing about 1e9 to cancellation near z = 1 (1e-8 seen; margin_test.py checks 1e-5..1e-4)."""
    return 1e-7 if L.dt else 1e-8


def _response(L, w):
    """L(jw) from python-control's frequency_response."""
    r = control.frequency_response(L, np.atleast_1d(w))
    return np.atleast_1d(r.magnitude).ravel() * np.exp(1j * np.atleast_1d(r.phase).ravel())


def _closed_loop_poles(L):
    return control.poles(control.feedback(L, 1))


@pytest.mark.parametrize("name", STABLE)
def test_phase_margin_and_crossover_match_control(name):
    L = STABLE[name]
    r = levtune.analyse(L)
    _, pm, _, _, wgc, _ = _minimum_margins(L)
    assert r.stable
    if math.isinf(pm):
        assert math.isinf(r.phase_margin_deg) and math.isnan(r.crossover_frequency)
        return
    assert r.phase_margin_deg == pytest.approx(pm, rel=_rel(L), abs=1e-9)
    assert r.crossover_frequency == pytest.approx(wgc, rel=_rel(L))
    # at levtune's crossover python-control's own response has |L| = 1 and 180 deg + arg L = PM
    # (to 1e-7 for the sampled ones: z-polynomials with poles clustered at z = 1 lose about 1e9 to
    # cancellation near z = 1, whichever way L is evaluated)
    Lc = _response(L, r.crossover_frequency)[0]
    assert abs(Lc) == pytest.approx(1.0, rel=1e-7 if L.dt else 1e-9)
    assert math.degrees(np.angle(-Lc)) == pytest.approx(r.phase_margin_deg, abs=1e-5 if L.dt else 1e-7)


@pytest.mark.parametrize("name", STABLE)
def test_gain_margins_are_the_phase_crossovers_next_to_unit_gain(name):
    # python-control returns one gain margin, the phase crossover nearest 0 dB; levtune the stable
    # interval (k_min, k_max) around k = 1 from the closed-loop eigenvalues. For these loops a
    # phase crossover is where a pole crosses the imaginary axis, so k_max is the smallest of
    # python-control's gm (returnall) above 1 and k_min the largest below 1 (0 / inf: none).
    L = STABLE[name]
    r = levtune.analyse(L)
    gm_all = _all_margins(L)[0]
    above, below = gm_all[gm_all > 1], gm_all[gm_all < 1]
    k_max = above.min() if above.size else math.inf
    k_min = below.max() if below.size else 0.0
    assert r.gain_interval == (r.gain_margin_lower, r.gain_margin_upper)
    assert r.gain_margin_upper == pytest.approx(k_max, rel=_rel(L))
    assert r.gain_margin_lower == pytest.approx(k_min, rel=_rel(L), abs=1e-12)
    gm = _minimum_margins(L)[0]
    if math.isfinite(gm):  # the one python-control reports is one of the two
        assert gm == pytest.approx(r.gain_margin_upper if gm > 1 else r.gain_margin_lower, rel=_rel(L))
    assert r.gain_margin_upper_db == pytest.approx(20 * math.log10(k_max) if k_max < math.inf else math.inf)
    assert r.gain_margin_lower_db == pytest.approx(-20 * math.log10(k_min) if k_min > 0 else math.inf)


def test_open_loop_unstable_plant_gets_both_gain_margins():
    # example21 at K = 1000 (pole at s = +0.0005): python-control reports only gm = 0.179 (the
    # crossover nearest 0 dB); the gain may also rise by 22.8 before the loop goes unstable.
    r = levtune.analyse(CONTINUOUS["example21_K1000"])
    assert _minimum_margins(CONTINUOUS["example21_K1000"])[0] == pytest.approx(r.gain_margin_lower, rel=1e-8)
    assert 0 < r.gain_margin_lower < 1 < r.gain_margin_upper < math.inf
    for k, stable in ((0.99 * r.gain_margin_lower, False), (1.01 * r.gain_margin_lower, True),
                      (0.99 * r.gain_margin_upper, True), (1.01 * r.gain_margin_upper, False)):
        assert np.all(_closed_loop_poles(k * CONTINUOUS["example21_K1000"]).real < 0) == stable


@pytest.mark.parametrize("name", STABLE)
def test_peak_sensitivity_matches_control(name):
    L = STABLE[name]
    r = levtune.analyse(L)
    _, _, sm, _, _, wms = _minimum_margins(L)
    if math.isfinite(sm):
        assert r.peak_sensitivity == pytest.approx(1 / sm, rel=1e-7)
        assert r.peak_sensitivity_frequency == pytest.approx(wms, rel=1e-4)
    else:
        # python-control finds no stationary minimum of |1 + L| and reports sm = inf; levtune's
        # Ms is max |S| on its grid, here the supremum approached at an end of the band, |S(0)|
        # or |S(j inf)|, which its grid reaches within 1e-4.
        ends = np.abs(1 / (1 + _response(L, [1e-9, 1e9])))
        assert r.peak_sensitivity == pytest.approx(ends.max(), rel=1e-4)
        assert r.peak_sensitivity <= ends.max() * (1 + 1e-12)
    assert r.iso14839_zone == ("A" if r.peak_sensitivity < 3 else "B" if r.peak_sensitivity < 4 else "C")


def _above_unit_gain_at_infinity(L):
    return not L.dt and abs(_response(L, 1e12)[0]) > 1


def _delay_margin_from_control(L):
    """min over python-control's gain crossovers of ((180 deg + arg L) mod 360 deg) / w_c [s];
    0 for a continuous loop with |L(j inf)| > 1 (test_loop_above_unit_gain_at_infinity_has_zero_delay_margin)."""
    if _above_unit_gain_at_infinity(L):
        return 0.0
    _, pm, _, _, wgc, _ = _all_margins(L)
    if not wgc.size:
        return math.inf
    return float(np.min(np.radians(np.mod(pm, 360.0)) / wgc))


@pytest.mark.parametrize("name", STABLE)
def test_delay_margin_from_controls_crossovers(name):
    L = STABLE[name]
    assert levtune.analyse(L).delay_margin_s == pytest.approx(_delay_margin_from_control(L), rel=_rel(L))


def _pade(T, order=8):
    return control.tf(*control.pade(T, order))


@pytest.mark.parametrize("name", [n for n in CONTINUOUS if 0 < levtune.analyse(CONTINUOUS[n]).delay_margin_s < math.inf])
def test_delay_margin_is_where_a_pade_delay_destabilises(name):
    L = CONTINUOUS[name]
    T = levtune.analyse(L).delay_margin_s
    assert np.all(_closed_loop_poles(L * _pade(0.995 * T)).real < 0)
    assert np.any(_closed_loop_poles(L * _pade(1.005 * T)).real > 0)


@pytest.mark.parametrize("name", DISCRETE)
def test_discrete_delay_margin_in_seconds_matches_whole_sample_delays(name):
    # a delay of N samples is z^-N = e^(-j w N dt) on the unit circle: the continuous delay N dt
    L = DISCRETE[name]
    T = levtune.analyse(L).delay_margin_s
    n = math.floor(T / L.dt)
    assert 0.01 < T / L.dt - n < 0.99  # not at a sample boundary: the check below is decisive
    for samples, stable in ((n, True), (n + 1, False)):
        delay = control.ss(control.tf([1], [1] + [0] * samples, L.dt)) if samples else 1
        poles = _closed_loop_poles(control.ss(L) * delay)
        assert np.all(np.abs(poles) < 1) == stable


def test_tsys4_several_crossovers():
    # margin_test.py: gain crossovers at 0.0850, 0.9373 and 1.0919 rad/s with phase margins
    # 97.59, -157.78 and 134.74 deg; the phase margin is the one nearest 0 (not the most
    # negative), the delay margin comes from the third crossover: 134.74 deg / 1.0919 rad/s.
    r = levtune.analyse(TSYS4)
    assert r.stable
    assert r.phase_margin_deg == pytest.approx(97.5941, abs=1e-3)
    assert r.crossover_frequency == pytest.approx(0.0850, abs=1e-4)
    assert r.delay_margin_s == pytest.approx(2.15, abs=0.01)
    assert r.delay_margin_s == pytest.approx(math.radians(134.7359) / 1.0919, rel=1e-3)
    assert r.gain_margin_upper == pytest.approx(2.2716, abs=1e-4)
    assert r.peak_sensitivity == pytest.approx(1 / 0.5591, rel=1e-4)


@pytest.mark.parametrize("L", [2 * s / (s + 1), CONTINUOUS["lead_above_0dB"]], ids=["typem1_K2", "lead_above_0dB"])
def test_loop_above_unit_gain_at_infinity_has_zero_delay_margin(L):
    # margin_test.py "typem1" at K = 2, L = 2 s / (s + 1): stable closed loop with PM -120 deg at
    # 0.577 rad/s, as python-control says; and 3 (10 + s) / (2 + s), which never crosses 0 dB.
    # Their delay margin is 0, not the crossover rule's 240 deg / 0.577 rad/s and inf: with
    # |L(j inf)| = |D| > 1, 1 + D e^(-sT) = 0 has roots with Re s -> ln|D| / T > 0 for every delay
    # T (python-control has no delay margin to compare). A Pade delay of 1 ms destabilises both.
    r = levtune.analyse(L)
    _, pm, _, _, wgc, _ = _minimum_margins(L)
    assert r.stable and r.phase_margin_deg == pytest.approx(pm, abs=1e-9)
    if math.isfinite(pm):
        assert r.crossover_frequency == pytest.approx(wgc, rel=1e-8)
    else:
        assert math.isnan(r.crossover_frequency)
    assert r.delay_margin_s == 0.0
    assert np.any(_closed_loop_poles(L * _pade(1e-3)).real > 0)


@pytest.mark.parametrize("name", UNSTABLE)
def test_unstable_closed_loop_gives_nan_margins(name):
    # python-control still reports margins here (e.g. PM 147 deg for the state-space case and
    # gm 0.01 for example21 at K = 1): they are not margins of a loop that is already unstable.
    # levtune reports NaN for all of them, as docs/python-api.md and LoopAnalysis document.
    L = UNSTABLE[name]
    r = levtune.analyse(L)
    assert not r.stable
    for value in (r.gain_margin_lower, r.gain_margin_upper, r.gain_margin_lower_db, r.gain_margin_upper_db,
                  r.phase_margin_deg, r.crossover_frequency, r.delay_margin_s, r.peak_sensitivity, *r.gain_interval):
        assert math.isnan(value)
    assert r.iso14839_zone == ""
    assert_same_roots(r.closed_loop_poles, _closed_loop_poles(L), rtol=1e-7)


@pytest.mark.parametrize("name", STABLE)
def test_closed_loop_poles_match_control(name):
    L = STABLE[name]
    r = levtune.analyse(L)
    expected = _closed_loop_poles(L)
    assert_same_roots(r.closed_loop_poles, expected, rtol=1e-6, atol=1e-12)
    s_plane = np.log(r.closed_loop_poles.astype(complex)) / L.dt if L.dt else r.closed_loop_poles
    np.testing.assert_allclose(r.closed_loop_poles_s, s_plane)
    assert r.dt == (L.dt or 0.0)


SLOW_AND_FAST = {
    "slow_corner_1e-4": 1e-4 / (s * (s / 1e-3 + 1)),
    "slow_poles_only": 10 / ((s / 1e-5 + 1) * (s / 1e-4 + 1)),
    "slow_integrator_1e-6": control.tf([1e-6], [1, 0]),
    "fast_corner_1e5": 1e5 / (s * (s / 1e6 + 1)),
    "fast_corner_1e7": 1e7 / (s * (s / 1e8 + 1)),
    "fast_integrator_1e8": control.tf([1e8], [1, 0]),
}


@pytest.mark.parametrize("name", SLOW_AND_FAST)
def test_slow_and_fast_crossovers_are_found(name):
    # the grid used to start at 1e-2 rad/s and end at 1e6: these crossovers lay outside it
    L = SLOW_AND_FAST[name]
    r = levtune.analyse(L)
    _, pm, _, _, wgc, _ = _minimum_margins(L)
    assert r.stable and math.isfinite(r.phase_margin_deg)
    assert r.phase_margin_deg == pytest.approx(pm, rel=1e-8)
    assert r.crossover_frequency == pytest.approx(wgc, rel=1e-8)
    assert r.delay_margin_s == pytest.approx(_delay_margin_from_control(L), rel=1e-8)


def test_tuple_input_without_dt_is_continuous():
    sys_ = control.ss(TSYS4)
    from_tuple = levtune.analyse((sys_.A, sys_.B, sys_.C, sys_.D))
    from_tf = levtune.analyse(TSYS4)
    assert from_tuple.dt == 0.0
    for field in ("phase_margin_deg", "crossover_frequency", "delay_margin_s", "gain_margin_upper", "peak_sensitivity"):
        assert getattr(from_tuple, field) == pytest.approx(getattr(from_tf, field), rel=1e-8)
    assert from_tuple.gain_margin_lower == from_tf.gain_margin_lower == 0.0


def test_tuple_input_with_dt_is_discrete():
    L = DISCRETE["gh-465"]
    sys_ = control.ss(L)
    from_tuple = levtune.analyse((sys_.A.tolist(), sys_.B.tolist(), sys_.C.tolist(), sys_.D.tolist(), L.dt))
    from_ss = levtune.analyse(sys_)
    assert from_tuple.dt == from_ss.dt == L.dt
    for field in ("phase_margin_deg", "crossover_frequency", "delay_margin_s", "gain_margin_upper", "peak_sensitivity"):
        assert getattr(from_tuple, field) == pytest.approx(getattr(from_ss, field), rel=1e-12)
    assert from_tuple.phase_margin_deg == pytest.approx(_minimum_margins(L)[1], rel=1e-4)


def test_bad_loop_gains_are_refused():
    with pytest.raises(ValueError, match="SISO"):
        levtune.analyse(control.ss([[-1.0]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]]))
    with pytest.raises(ValueError, match="sample time"):
        levtune.analyse(control.tf([1], [1, -0.5], True))
    with pytest.raises(ValueError, match="improper"):
        levtune.analyse(SimpleNamespace(num=[1.0, 0.0, 0.0], den=[1.0, 1.0], dt=0.0))
    with pytest.raises(TypeError):
        levtune.analyse("1/s")
    with pytest.raises(ValueError, match=r"\(A, B, C, D\)"):
        levtune.analyse(([[0.0]], [[1.0]], [[1.0]]))


def test_result_is_frozen():
    import dataclasses

    r = levtune.analyse(TSYS4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.phase_margin_deg = 0.0


def test_import_levtune_stays_cheap():
    code = (
        "import sys, levtune\n"
        "heavy = [m for m in ('numpy', 'scipy', 'control', 'levtune.api', 'levtune.loop.analysis') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "r = levtune.analyse(([[-1.0]], [[1.0]], [[2.0]], [[0.0]]))\n"
        "assert abs(r.crossover_frequency - 3 ** 0.5) < 1e-9, r\n"
        "assert not [m for m in ('scipy', 'control') if m in sys.modules]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("L", [TSYS4, CONTINUOUS["non_minimum_phase"], CONTINUOUS["lead_above_0dB"],
                               CONTINUOUS["type3"], 1000 * EXAMPLE21, DISCRETE["gh-523a"], 1 / (s + 1) ** 3],
                         ids=["tsys4", "nmp", "biproper", "type3", "example21", "discrete", "no_zeros"])
def test_state_space_zeros_match_control(L):
    # the zeros place levtune's frequency grid (loops.siso_zeros: feedthrough or zero dynamics)
    from levtune.loop import analysis as loops

    sys_ = control.ss(L)
    zeros = loops.siso_zeros(sys_.A, sys_.B[:, 0], sys_.C[0], sys_.D[0, 0])
    assert_same_roots(zeros, control.zeros(L), rtol=1e-6, atol=1e-9)
