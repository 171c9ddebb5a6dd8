"""Parts compose: the observer and the DOB with the oscillator PID of paper 000,
cross-checked against an independent python-control model, exported and refused by rule.

The independent model steps the multi-rate loop sample by sample as the MCU runs it: the coil
and mechanics ZOH-discretised by python-control at the current-loop rate, the current PI, the
PID (written from its transfer functions: K (1 + 1/(T_N s)) on the error, and either
-K T_V s/(T_f s + 1) on the measured gap or -K T_V on the observer's velocity estimate), the
zero-current integrator, the observer from its gains (thesis Eq. 4.17) and the DOB from its
transfer functions (Eq. 4.20), each discretised by python-control's c2d, one sample of delay per
loop. The eigenvalues of its one-period map are the as-run closed-loop poles.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from conftest import config_variant, run_cli
from numeric import assert_same_roots
from test_thesis_loops import _c2d, _dob, _observer, _one_period, _plant

from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

METHODS = {"backward-euler": "backward_diff"}


def _c2d_tf(num, den, dt, method):
    return _c2d(control.tf(num, den), dt, METHODS.get(method, method))


def paper_cascade_monodromy(d):
    """Independent as-run model of the paper cascade with its observer and DOB (see module)."""
    op, cur, g, cfg = d.operating_point, d.current_loop, d.gains, d.config
    dt_c, dt = cur.sample_time, g.gap_dt
    m = round(dt / dt_c)
    plant = _c2d(_plant(op), dt_c, "zoh")
    pi = _c2d_tf([cur.applied_kp, cur.applied_kp / cur.applied_tn], [1, 0], dt_c, cfg.current_loop.discretization)
    method = cfg.gap_loop.discretization
    pi_gap = _c2d_tf([g.k_pid * g.tn, g.k_pid], [g.tn, 0], dt, method)  # K (1 + 1/(T_N s)) on e
    obs = _observer(d, op, dt) if d.observer is not None else None
    tf_ = g.tv / g.filter_n
    deriv = None if obs else _c2d_tf([-g.k_pid * g.tv, 0.0], [tf_, 1.0], dt, method)
    zc = _c2d_tf([-g.zero_current_gain], [1, 0], dt, g.zero_current_method) if g.zero_current_gain else None
    dob = _dob(d, op, dt) if d.dob is not None else None
    sizes = [3, pi.n, 1, pi_gap.n, deriv.n if deriv else 0, 1, obs.n if obs else 0,
             dob.n if dob else 0, zc.n if zc else 0]
    cuts = np.cumsum([0] + sizes)

    def period(state):
        xp, xpi, dv, xg, xd, di, xo, xq, xz = (state[cuts[i]:cuts[i + 1]].copy() for i in range(9))
        gap, current = plant.C @ xp
        applied = di[0]
        ref = zc.out(xz, current)[0] if zc else 0.0
        e = ref - gap
        u = pi_gap.out(xg, e)[0]
        xg = pi_gap.step(xg, e)
        if obs is None:
            u += deriv.out(xd, gap)[0]
            xd = deriv.step(xd, gap)
        else:
            _, v_hat = obs.out(xo, [current, gap])
            u -= g.k_pid * g.tv * v_hat
            xo = obs.step(xo, [current, gap])
        if dob is not None:
            u -= dob.out(xq, [applied, gap])[0]
            xq = dob.step(xq, [applied, gap])
        if zc:
            xz = zc.step(xz, current)
        di = np.array([u])
        for _ in range(m):
            current = (plant.C @ xp)[1]
            err = applied - current
            v = pi.out(xpi, err)[0]
            xpi = pi.step(xpi, err)
            xp = plant.step(xp, dv[0])
            dv = np.array([v])
        return np.concatenate([xp, xpi, dv, xg, xd, di, xo, xq, xz])

    return _one_period(period, cuts[-1])


CASES = {
    "paper": {},
    "observer": {"observer": {"tau": 0.004}},
    "observer-no-zero-current": {"observer": {"tau": 0.002}, "zero_current": None},
    "dob": {"dob": {"tau": 0.01}},
    "observer-dob": {"observer": {"tau": 0.004}, "dob": {"tau": 0.004}},
    "dob-backward-euler": {"dob": {"tau": 0.01, "discretization": "backward-euler"},
                           "gap_loop.discretization": "backward-euler"},
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    return design(config_variant(**CASES[request.param]))


def test_as_run_poles_match_independent_model(case):
    theirs = np.linalg.eigvals(paper_cascade_monodromy(case))
    ours = case.closed_loop.poles_z
    # Tustin blocks of the independent model may carry states that are exactly 0: compare the
    # non-trivial poles.
    theirs = theirs[np.abs(theirs) > 1e-12] if ours.size < theirs.size else theirs
    assert_same_roots(ours, theirs, atol=1e-8)
    assert case.closed_loop.stable and np.max(np.abs(theirs)) < 1


def test_observer_feeds_the_derivative_path():
    d = design(config_variant(observer={"tau": 0.004}))
    assert d.observer is not None and any("observer's velocity estimate" in n for n in d.notes)
    plain = design(config_variant())
    # the observer's estimate replaces the filtered derivative: same P, I, K_c design
    assert d.gap_loop.pid == plain.gap_loop.pid
    assert d.closed_loop.phase_margin_deg != pytest.approx(plain.closed_loop.phase_margin_deg, abs=0.5)


def test_dob_scales_the_kc_interval_by_redesign_not_by_loop_gain():
    # With a DOB reading the applied command, scaling K_PID is not scaling the loop gain at the
    # break: the K_c interval is found by rebuilding the loop, and its ends are where it fails.
    from dataclasses import replace

    from levtune.loop import assembly
    from levtune.loop.analysis import stable_at

    d = design(config_variant(dob={"tau": 0.01}))
    lo, hi = d.kc_stability_interval
    assert 2.0 < lo < 3.5 < hi
    g, loop = d.gains, d.loop_parts

    def stable(kc):
        k = (kc - 1.0) / (3.5 - 1.0)
        trial = replace(loop, cascade=replace(g, k_pid=g.k_pid * k))
        return bool(stable_at(assembly.as_run_model(trial), [1.0])[0])

    assert stable(lo * 1.001) and not stable(lo * 0.999)
    assert stable(hi * 0.999) and not stable(hi * 1.001)
    # ... and the loop-gain interval (what scaling L would give) is a different one
    from levtune.pipeline.verdicts import kc_interval

    assert kc_interval(3.5, d.closed_loop.gain_interval)[1] != pytest.approx(hi, rel=1e-3)


def _variant_file(tmp_path, text_edit):
    from conftest import PAPER_CONFIG

    text = PAPER_CONFIG.read_text(encoding="utf-8")
    old, new = text_edit
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def test_paper_cascade_with_observer_exports_gap_step_on_the_velocity_estimate(tmp_path):
    path = _variant_file(tmp_path, ("[zero_current]", "[observer]\ntau = 0.004\n\n[zero_current]"))
    result = run_cli("export-header", path, "--target", "stm32", "-o", "-")
    assert result.returncode == 0, result.stderr
    text = result.stdout
    assert "gap_step(" in text and "float vel_est" in text and "observer_step(" in text
    assert "arm_pid: not emitted" in text and "ARM_PID_A0" not in text


def test_paper_cascade_with_dob_exports_dob_step_and_arm_pid(tmp_path):
    path = _variant_file(tmp_path, ("[zero_current]", "[dob]\ntau = 0.01\n\n[zero_current]"))
    # PM 11 deg as run, under the paper config's min_phase_margin of 20 deg: exported only with --force
    assert run_cli("export-header", path, "--target", "stm32", "-o", "-").returncode == 2
    result = run_cli("export-header", path, "--target", "stm32", "-o", "-", "--force")
    assert result.returncode == 0, result.stderr
    assert "dob_step(" in result.stdout and "ARM_PID_A0" in result.stdout
    assert "FORCED EXPORT: fails requirements.min_phase_margin" in result.stdout


def test_unstable_dob_is_refused_with_its_key_and_the_stable_taus(tmp_path):
    path = _variant_file(tmp_path, ("[zero_current]", "[dob]\ntau = 0.004\n\n[zero_current]"))
    result = run_cli("design", path)
    assert result.returncode == 2
    assert "dob.tau" in result.stderr and "are stable as run" in result.stderr
