"""The thesis 001 actuator models beside "hybrid-circuit" and the thesis controllers on any
actuator: every combination designs and is analysed as run."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from conftest import CONFIGS

from levtune.config import Config
from levtune.pipeline.run import design
from levtune.plant.hybrid import MU0


def data(name):
    d = tomllib.loads((CONFIGS / name).read_text(encoding="utf-8"))
    d.pop("requirements", None)
    return d


def test_linearized_with_the_printed_table_3_1_coefficients():
    # Table 3.1 rows k_i 4.84 N/A, k_x -2.59e3 N/m, L0 24.1 mH given directly (model
    # "linearized"): Eq. 3.5 gives gains 0.4 % from the printed ones, whereas the fit's
    # coefficients reproduce them (ERRATA 001-2).
    d = data("ahmed2016-pd.toml")
    a = d["actuator"]
    a["model"] = "linearized"
    del a["inductance"]
    a["linearized"] = {"k_i": 4.84, "k_x": -2590.0, "inductance": 24.1e-3}
    r = design(Config.model_validate(d))
    op = r.operating_point
    assert (op.k_i, op.k_x, op.inductance) == (4.84, -2590.0, 24.1e-3)
    assert np.isnan(op.force) and np.isnan(op.holding_current)  # no force model to check
    pd = r.gap_loop.pd
    assert pd.k_p == pytest.approx(-773, rel=0.005) and pd.k_d == pytest.approx(-9.68, rel=0.006)
    fit = design(Config.model_validate(data("ahmed2016-pd.toml"))).gap_loop.pd
    assert abs(fit.k_p / -773 - 1) < abs(pd.k_p / -773 - 1)
    assert r.closed_loop.stable


def test_c_core_coefficients_follow_eqs_2_6_2_10_2_11():
    # Eq. 2.6 C-core (illustrative geometry: the thesis gives no pole area), bias solved from
    # the force balance (noted), k_x and k_i by the closed forms of Eqs. 2.10 and 2.11.
    d = data("ahmed2016-state-feedback.toml")
    a = d["actuator"]
    a.update(model="c-core", gap=2e-3, gap_range=[0.5e-3, 4e-3])
    del a["inductance"], a["bias_current"]
    a["c_core"] = {"pole_area": "12 cm^2", "core_length": 0.25, "core_permeability": 2000}
    r = design(Config.model_validate(d))
    op = r.operating_point
    N, A, i, length = 400, 12e-4, op.bias_current, 2e-3 * 2 + 0.25 / 2000
    assert op.inductance == pytest.approx(N**2 * MU0 * A / length, rel=1e-12)
    assert op.k_x == pytest.approx(-4 * i**2 * N**2 * MU0 * A / length**3, rel=1e-12)
    assert op.k_i == pytest.approx(2 * i * N**2 * MU0 * A / length**2, rel=1e-12)
    assert op.force == pytest.approx(op.weight, rel=1e-12) and op.bias_source == "force balance"
    assert any("bias_current omitted" in n for n in r.notes)
    assert r.closed_loop.stable


def test_c_core_magnet_by_coercivity_or_current_is_the_same_actuator():
    # Eq. 5.3 with i_m = 2 H_c l_m / N (ERRATA 001-6): giving H_c or i_m is the same magnet;
    # the zero-power loop settles at the force balance at i = 0.
    base = data("ahmed2016-zero-power.toml")
    a = base["actuator"]
    a.update(model="c-core", gap=2.5e-3, gap_range=[0.5e-3, 5e-3])
    del a["inductance"]
    designs = []
    for magnet in ({"coercivity": 2e5}, {"magnet_current": 2 * 2e5 * 1e-3 / 400}):
        a["c_core"] = {"pole_area": 12e-4, "core_length": 0.25, "core_permeability": 2000,
                       "magnet_thickness": 1e-3, **magnet}
        designs.append(design(Config.model_validate(base)))
    one, two = designs
    assert one.operating_point.magnet_current == pytest.approx(1.0, rel=1e-12)
    assert one.operating_point.gap == pytest.approx(two.operating_point.gap, rel=1e-12)
    assert one.zero_power.k == pytest.approx(two.zero_power.k, rel=1e-12)
    op = one.operating_point
    assert op.force == pytest.approx(op.weight, rel=1e-10) and op.bias_current == 0.0
    assert op.gap == pytest.approx(op.zero_current_gap, rel=1e-12)


def test_paper_actuator_with_thesis_controllers():
    # The hybrid actuator of paper 000 with the CDM cascade and with the zero-power loop: the
    # zero-power loop settles at the magnets' zero-current gap (1.109 mm, ERRATA 000-8).
    d = data("rickwaertz2021.toml")
    del d["zero_current"]
    d["current_loop"] = {"method": "cdm", "sample_time": 50e-6, "tau": 0.5e-3}
    d["gap_loop"] = {"method": "cdm-pd", "sample_time": 1e-3, "tau": 0.03}
    r = design(Config.model_validate(d))
    assert r.kind == "cdm-cascade" and r.closed_loop.stable and r.gains is None
    # L0 of the CDM PI is the measured coil inductance (ERRATA 000-9): K_P = 2.5 L0/tau_c - R.
    assert r.current_loop.kp == pytest.approx(2.5 * 389e-6 / 0.5e-3 - 1.064, rel=1e-12)
    zp = data("rickwaertz2021.toml")
    for name in ("zero_current", "current_loop", "gap_loop"):
        del zp[name]
    zp["zero_power"] = {"method": "state-feedback-integral", "sample_time": 1e-4, "tau": 0.03}
    r = design(Config.model_validate(zp))
    assert r.kind == "zero-power" and r.closed_loop.stable
    assert r.operating_point.gap == pytest.approx(r.operating_point.zero_current_gap, rel=1e-9)
    assert r.operating_point.gap == pytest.approx(1.109e-3, rel=1e-3)


def test_cdm_cascade_with_the_zero_current_loop():
    # Paper 000 Fig. 5 on the thesis PD (magnet actuator at its zero-power point): the integral
    # on the current adds the slow real pole -K_r |k_x| / k_i, as run.
    d = data("ahmed2016-pd.toml")
    a = d["actuator"]
    a["inductance"]["magnet_current"] = 4.24
    a.update(gap=7.1e-3, bias_current=0.0)
    d["zero_current"] = {"gain": 0.5e-3}
    r = design(Config.model_validate(d))
    slow = r.closed_loop.poles[np.argmax(r.closed_loop.poles.real)]
    assert abs(slow.imag) < 1e-9
    assert slow.real == pytest.approx(r.zero_current.pole_estimate, rel=0.05)
    assert r.closed_loop.stable and r.loop_parts.zero_current_gain == 0.5e-3
