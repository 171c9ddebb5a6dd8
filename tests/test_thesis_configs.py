"""Thesis 001 (Ahmed 2016) tables reproduced from the bundled configs, through load_config +
design and through ``levtune design --json``.

Each assertion names the table row it reproduces and the erratum it relies on; "within 1 %" is
the issue's tolerance. The printed value is the reference, except where docs/errata.md corrects it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import CONFIGS, run_cli

from levtune.config import load_config
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

REL = 0.01
PD = CONFIGS / "ahmed2016-pd.toml"
OBSERVER_DOB = CONFIGS / "ahmed2016-observer-dob.toml"
STATE_FEEDBACK = CONFIGS / "ahmed2016-state-feedback.toml"
ZERO_POWER = CONFIGS / "ahmed2016-zero-power.toml"
ALL = (PD, OBSERVER_DOB, STATE_FEEDBACK, ZERO_POWER)


@pytest.fixture(scope="module")
def designs():
    return {path.name: design(load_config(path)) for path in ALL}


@pytest.fixture(scope="module")
def cli_json():
    out = {}
    for path in ALL:
        result = run_cli("design", path, "--json")
        assert result.returncode == 0, result.stderr
        assert "Traceback" not in result.stderr
        out[path.name] = (json.loads(result.stdout), result.stderr)
    return out


def close(value, printed, rel=REL):
    return value == pytest.approx(printed, rel=rel)


# ---- Table 3.1 (configs/ahmed2016-pd.toml) -----------------------------------------------------


def test_table_3_1_inductance_at_8mm(designs):
    # Table 3.1 row "L_0 [H] 24.1e-3": L(8 mm) of Eq. 2.23 with ERRATA 001-1 (p2 = 9.267e-5).
    assert close(designs["ahmed2016-pd.toml"].operating_point.inductance, 24.1e-3)


def test_table_3_1_pd_gains(designs):
    # Table 3.1 / Sec. 3.1.2 "k_P = -773 [A/m], k_D = -9.68 [As/m], tau_D = 0.01 [sec]" at
    # tau = 0.05 s, Eq. 3.5, plant from the fit at 8 mm / 4.7 A (ERRATA 001-2: k_i 4.81, k_x -2559).
    d = designs["ahmed2016-pd.toml"]
    assert d.kind == "cdm-cascade"
    assert close(d.gap_loop.pd.k_p, -773)
    assert close(d.gap_loop.pd.k_d, -9.68)
    assert close(d.gap_loop.pd.tau_d, 0.01)
    assert close(d.operating_point.k_i, 4.81) and close(d.operating_point.k_x, -2559)
    # Table 3.1 rows "k_i 4.84, k_x -2.59e3" are 0.6 % / 1.2 % from the fit (ERRATA 001-2).
    assert close(d.operating_point.k_i, 4.84, rel=0.015) and close(d.operating_point.k_x, -2590, rel=0.015)
    # k_ref is the inverse DC gain of the loop (Sec. 3.1): x/x_ref = 1 at s = 0 in Eq. 3.3.
    op, pd = d.operating_point, d.gap_loop.pd
    assert -op.k_i * pd.k_ref / (op.k_x - op.k_i * pd.k_p) == pytest.approx(1.0, rel=1e-12)


def test_table_3_1_bias_is_close_to_but_not_an_equilibrium(designs):
    # ERRATA 001-9: the force balance of the fit at 8 mm needs 4.72 A for 1.165 kg.
    d = designs["ahmed2016-pd.toml"]
    assert close(d.operating_point.holding_current, 4.72)
    assert d.operating_point.bias_current == 4.7


def test_table_3_1_cli_json(cli_json):
    # gap_loop.{kp, kd, tau_d, k_ref} and a cdm object for cdm-pd;
    # current_loop.{kp, ki} and its cdm object for the CDM PI (Table 4.3's tau_c, ERRATA 001-3).
    data, stderr = cli_json["ahmed2016-pd.toml"]
    gap, cur = data["gap_loop"], data["current_loop"]
    assert data["kind"] == "cdm-cascade" and gap["method"] == "cdm-pd" and cur["method"] == "cdm"
    assert close(gap["kp"], -773) and close(gap["kd"], -9.68) and close(gap["tau_d"], 0.01)
    assert gap["k_ref"] < 0
    assert close(cur["kp"], 4.33) and close(cur["ki"], 603.7)
    for obj, order in ((gap["cdm"], 3), (cur["cdm"], 2)):
        assert set(obj) >= {"tau", "gammas", "coefficients", "stability_limits"}
        assert len(obj["coefficients"]) == order + 1 and len(obj["gammas"]) == order - 1
    assert gap["cdm"]["tau"] == 0.05 and gap["cdm"]["gammas"] == [2.5, 2.0]
    assert gap["cdm"]["stability_limits"] == pytest.approx([0.5, 0.4])  # Sec. 3.1.2: gamma_2* = 0.4
    assert data["closed_loop"]["kc_stability_limit"] is None  # NaN as null: no K_c here
    assert "marginal as run" in stderr


# ---- Table 4.3 (configs/ahmed2016-observer-dob.toml) -------------------------------------------


def test_table_4_3_plant_pd_and_current_pi(designs):
    # Table 4.3 rows: k_i 4.50 N/A, k_x -2.24e3 N/m (fit at 8 mm and the stated 4.4 A, ERRATA
    # 001-9), k_P -756 A/m, k_D -10.34 A s/m (tau 0.05 s), K_P 4.33 V/A, K_I 603.7 V/(A s)
    # (tau_c 0.01 s; printed 6.037, ERRATA 001-3).
    d = designs["ahmed2016-observer-dob.toml"]
    op = d.operating_point
    assert close(op.k_i, 4.50) and close(op.k_x, -2.24e3) and close(op.inductance, 24.1e-3)
    assert close(d.gap_loop.pd.k_p, -756) and close(d.gap_loop.pd.k_d, -10.34)
    assert close(d.current_loop.kp, 4.33) and close(d.current_loop.ki, 603.7)
    # ERRATA 001-3: K_P = 2.5 L0/tau_c - R, K_I = 2.5 L0/tau_c^2.
    assert d.current_loop.kp == pytest.approx(2.5 * op.inductance / 0.01 - 1.7, rel=1e-12)
    assert d.current_loop.ki == pytest.approx(2.5 * op.inductance / 0.01**2, rel=1e-12)


def test_table_4_3_stated_bias_is_not_an_equilibrium(designs, cli_json):
    # ERRATA 001-9: 4.4 A at 8 mm is 13 % short of m g; levtune warns and linearises there.
    d = designs["ahmed2016-observer-dob.toml"]
    op = d.operating_point
    assert not op.is_equilibrium
    assert op.force / op.weight == pytest.approx((4.4 / op.holding_current) ** 2, rel=1e-9)
    assert 0.12 < 1 - op.force / op.weight < 0.14
    data, stderr = cli_json["ahmed2016-observer-dob.toml"]
    assert "is not an equilibrium" in stderr and data["operating_point"]["equilibrium"] is False


def test_table_4_3_observer_and_dob(designs, cli_json):
    # Table 4.3 rows tau_O = 0.012 s (ERRATA 001-7) and tau_Q = 0.01 s: observer gains of
    # Eq. 4.18 matched to 1 + tau_O s + tau_O^2/2.5 s^2, Q filter of Eq. 4.20.
    d = designs["ahmed2016-observer-dob.toml"]
    op = d.operating_point
    assert d.observer.l1 == pytest.approx(2.5 / 0.012, rel=1e-12)
    assert d.observer.l2 == pytest.approx(2.5 / 0.012**2 - op.k_x / op.mass, rel=1e-12)
    np.testing.assert_allclose(d.dob.q_den, [0.01**2 / 2.5, 0.01, 1.0])
    data, _ = cli_json["ahmed2016-observer-dob.toml"]
    ob, dob = data["observer"], data["dob"]
    assert set(ob) >= {"l1", "l2", "poles"} and set(dob) >= {"tau", "q_num", "q_den"}
    assert dob["tau"] == 0.01 and dob["q_num"] == [1.0]
    assert set(dob["effect"]) == {"with_dob", "without_dob"}
    # Both observers run at the gap loop's rate.
    assert ob["sample_time"] == dob["sample_time"] == data["gap_loop"]["sample_time"] == 2e-3


# ---- Sec. 3.2 (configs/ahmed2016-state-feedback.toml) ------------------------------------------


def test_sec_3_2_state_feedback_gains(designs, cli_json):
    # Sec. 3.2 "k1 = -3539 [V/m], k2 = -67.3 [Vs/m], k3 = 1.75 [V/A]" at tau_3 = 0.035 s,
    # Eqs. 3.18-3.20, Table 3.1 plant from the fit (ERRATA 001-1, 001-2).
    d = designs["ahmed2016-state-feedback.toml"]
    k1, k2, k3 = d.state_feedback.k
    assert close(k1, -3539) and close(k2, -67.3) and close(k3, 1.75)
    assert d.current_loop is None and d.current_loop_analysis is None  # centralised
    data, _ = cli_json["ahmed2016-state-feedback.toml"]
    assert data["current_loop"] is None and data["gap_loop"]["method"] == "state-feedback"
    assert [close(a, b) for a, b in zip(data["gap_loop"]["k"], (-3539, -67.3, 1.75))] == [True] * 3
    assert len(data["gap_loop"]["cdm"]["target_poles"]) == 3


def test_sec_3_2_report_shows_target_and_achieved_poles():
    # The achieved continuous poles beside the CDM roots, and the discrete
    # ones at the configured sample time.
    result = run_cli("design", STATE_FEEDBACK)
    assert result.returncode == 0, result.stderr
    assert "CDM target roots beside the achieved continuous poles" in result.stdout
    assert "model (c) as run (z at 2 ms" in result.stdout


# ---- Table 5.1 (configs/ahmed2016-zero-power.toml) ---------------------------------------------


def test_table_5_1_zero_power_gains(designs):
    # Table 5.1 rows "k1 -3407, k2 -65.5, k3 1.65" (V/m, V s/m, V/A per ERRATA 001-4) at
    # tau_z = 0.075 s, Eqs. 5.8-5.9 (ERRATA 001-5), the fit with i_m = 4.24 A at the zero-power
    # gap (ERRATA 001-8).
    d = designs["ahmed2016-zero-power.toml"]
    k1, k2, k3 = d.zero_power.k
    assert close(k1, -3407) and close(k2, -65.5) and close(k3, 1.65)


def test_table_5_1_k_e_from_the_formula(designs):
    # ERRATA 001-4: Table 5.1 prints k_e = -5; the Sec. 5.3 formula k_e = a_0 m L0 / k_x gives
    # about -40.7 with the printed plant, -40.2 with the fit's (1.1 %): held to 1.5 %.
    d = designs["ahmed2016-zero-power.toml"]
    op, zp = d.operating_point, d.zero_power
    a0 = 2.5**3 * 2**2 * 2 / 0.075**4
    assert zp.ke == zp.ke_formula == pytest.approx(a0 * op.mass * op.inductance / op.k_x, rel=1e-12)
    assert close(zp.ke, -40.7, rel=0.015) and not zp.ke_override


def test_table_5_1_settles_at_the_zero_power_gap(designs, cli_json):
    # ERRATA 001-8: the loop settles (and is linearised) at 7.09 mm, where L0 = 25.2 mH
    # (Table 5.1 row "L_0 25.2e-3") and k_i = 2 m g / i_m; the report says it differs from the
    # configured 7.5 mm (x0 5.5 mm + l_m 2 mm).
    d = designs["ahmed2016-zero-power.toml"]
    op = d.operating_point
    assert close(op.gap, 7.09e-3) and op.configured_gap == 7.5e-3
    assert close(op.inductance, 25.2e-3)
    assert op.k_i == pytest.approx(2 * op.weight / 4.24, rel=1e-12)
    assert op.force == pytest.approx(op.weight, rel=1e-12) and op.bias_current == 0.0
    assert close(op.zero_current_gap, 7.09e-3) and d.zero_power.gap == op.gap
    data, stderr = cli_json["ahmed2016-zero-power.toml"]
    zp = data["zero_power"]
    assert set(zp) >= {"method", "k", "ke", "gap"} and zp["method"] == "state-feedback-integral"
    assert close(zp["gap"], 7.09e-3)
    assert "note: the zero-power loop settles" in stderr and "7.5 mm" in stderr


def test_table_5_1_printed_k_e_as_override(tmp_path):
    # ERRATA 001-4: the printed k_e = -5 runs as an override; k1..k3 stay the CDM design, the
    # formula's value is reported beside it.
    source = ZERO_POWER.read_text(encoding="utf-8").replace("# ke = -5.0 ", "ke = -5.0   ", 1)
    path = tmp_path / "zp-ke5.toml"
    path.write_text(source, encoding="utf-8")
    d, base = design(load_config(path)), design(load_config(ZERO_POWER))
    assert d.zero_power.ke == -5.0 and d.zero_power.ke_override
    assert d.zero_power.ke_formula == base.zero_power.ke_formula and d.zero_power.k == base.zero_power.k
    assert d.closed_loop.stable and any("override" in n for n in d.notes)


# ---- all configs -------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ALL, ids=[p.name for p in ALL])
def test_config_states_table_inputs_and_errata(path):
    # Each bundled config says which table it reproduces, with which inputs.
    header = "".join(line for line in path.read_text(encoding="utf-8").splitlines(True)
                     if line.startswith("#"))
    assert "Ahmed" in header and ("Table" in header or "Sec." in header)
    assert "ERRATA 001-" in header and "Reproduces" in header
    assert "2 ms" in header or "T_pwm" in header


@pytest.mark.parametrize("path", ALL, ids=[p.name for p in ALL])
def test_as_run_verdict_is_reported_plainly(path, designs, cli_json):
    # Model (c) decides; the thesis gains are stable as run at 2 ms but
    # below levtune's default margins, which the design says in a warning, and which each
    # config records in its commented [requirements].
    d = designs[path.name]
    a = d.closed_loop
    assert a.stable and a.dt == 2e-3 and d.closed_loop_paper is not None
    assert a.phase_margin_deg < d.closed_loop_paper.phase_margin_deg
    assert a.phase_margin_deg < 30 and any(w.startswith("marginal as run") for w in d.warnings)
    req = d.config.requirements
    assert req is not None and req.min_phase_margin <= a.phase_margin_deg
    assert req.min_gain_margin_lower <= a.gain_margin_lower_db
    assert req.min_gain_margin_upper <= a.gain_margin_upper_db
    data, _ = cli_json[path.name]
    assert data["closed_loop"]["model"] == "as-run" and data["closed_loop_paper"]["model"] == "ideal"
    text = json.dumps(data)
    assert "NaN" not in text and "Infinity" not in text
    if d.kind == "cdm-cascade":
        assert 5.0 < a.phase_margin_deg < 15.0  # the published PD designs, lightly damped at 2 ms
    assert math.isfinite(a.delay_margin_s) and a.iso14839_zone in "ABCD"


def test_check_passes_on_the_thesis_configs():
    result = run_cli("check", *ALL)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("path", ALL, ids=[p.name for p in ALL])
def test_tables_and_verdict(path, designs):
    # The rich report of every thesis design: its tables and the one-line as-run verdict.
    result = run_cli("design", path)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    d = designs[path.name]
    assert f"phase margin {d.closed_loop.phase_margin_deg:.1f}°" in result.stdout
    assert "verdict (model (c), as run): stable but marginal" in result.stdout
    for title in ("Operating point", "Closed loop", "model (c) as run"):
        assert title in result.stdout
    if d.observer is not None:
        assert "Luenberger observer" in result.stdout and "Disturbance observer" in result.stdout
