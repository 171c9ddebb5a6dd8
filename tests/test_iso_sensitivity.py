"""The ISO 14839-3 sensitivity: an injection d added to the gap sensor's signal, S = (measurement
+ d)/d, every other path (the current the zero-current loop reads, the observer's current input,
the state feedback's current) closed. Reproduced on the paper config, cross-checked against a
loop that python-control builds from levtune's blocks with the injection at the sensor."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from conftest import CONFIGS, run_cli

from levtune.config import load_config
from levtune.loop import assembly
from levtune.loop.batch import loop_polynomials
from levtune.loop.figures import analyse_batch
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

ALL = sorted(p.name for p in CONFIGS.glob("*.toml"))


@pytest.fixture(scope="module", params=ALL)
def designed(request):
    return design(load_config(CONFIGS / request.param))


def test_paper_ms_at_the_sensor_is_3_112(paper_design):
    # The paper config as run: 3.068 with the loop cut at the current command i_ref (what
    # design reported as Ms before), 3.112 at the gap sensor, where ISO 14839-3 injects: the
    # zero-current loop, which reads the coil current, stays closed there.
    a = paper_design.closed_loop
    assert a.peak_sensitivity == pytest.approx(3.068, abs=5e-4)
    assert a.iso_peak_sensitivity == pytest.approx(3.112, abs=5e-4)
    assert a.iso_peak_sensitivity / a.peak_sensitivity - 1 == pytest.approx(0.014, abs=1e-3)
    assert a.iso14839_zone == "B"
    # at 1 Hz the sensor sees 8.9 dB more sensitivity (the zero-current loop's band)
    model = assembly.as_run_model(paper_design.loop_parts)
    w = np.array([2 * np.pi * 1.0])
    at_cut = -20 * np.log10(np.abs(model.polynomials.one_plus_loop_gain(w)))
    at_sensor = -20 * np.log10(np.abs(model.polynomials.at_sensor().one_plus_loop_gain(w)))
    assert float(at_sensor[0] - at_cut[0]) == pytest.approx(8.9, abs=0.05)  # -5.39 dB against -14.29


def _name(names):
    return [n.replace(".", "__") for n in names]


def control_sensitivity(d) -> tuple[control.InputOutputSystem, float]:
    """S from an injection d at the gap sensor to what the controllers read, built by
    python-control's interconnect from levtune's model (c) blocks: every wired input a static
    sum of its signals, the gap measurement replaced by gap_read = measurement + d."""
    blocks, wiring, _ = assembly.as_run_blocks(d.loop_parts)
    dt = blocks[0].dt
    measured = "gap_meas" if any(assembly.GAP_SENSOR_INPUT in b.inputs for b in blocks) else "gap"
    systems = [control.ss(b.A, b.B, b.C, b.D, dt, inputs=_name(b.inputs), outputs=_name(b.outputs), name=f"b{i}")
               for i, b in enumerate(blocks)]
    for j, (name, feeds) in enumerate(wiring.items()):
        signals = [s if name == assembly.GAP_SENSOR_INPUT or s != measured else "gap_read" for _, s in feeds]
        systems.append(control.ss(np.zeros((0, 0)), np.zeros((0, len(feeds))), np.zeros((1, 0)),
                                  np.array([[g for g, _ in feeds]]), dt, inputs=_name(signals),
                                  outputs=_name([name]), name=f"w{j}"))
    systems.append(control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[1.0, 1.0]]), dt,
                              inputs=[measured, "d"], outputs=["gap_read"], name="inject"))
    return control.interconnect(systems, inplist=["d"], outlist=["gap_read"], check_unused=False), dt


def test_sensor_sensitivity_matches_python_control(designed):
    theirs_sys, dt = control_sensitivity(designed)
    w = np.geomspace(0.05, np.pi / dt * 0.999, 400)
    theirs = theirs_sys(np.exp(1j * w * dt)).ravel()
    # the design's model (eigenvalue polynomials) and the batch engine's (characteristic sums)
    model = assembly.as_run_model(designed.loop_parts)
    for polys in (model.polynomials, loop_polynomials(designed.loop_parts)):
        ours = 1.0 / polys.at_sensor().one_plus_loop_gain(w).ravel()
        np.testing.assert_allclose(ours, theirs, rtol=1e-9)


def test_batch_and_design_agree_on_the_iso_figure(designed):
    f = analyse_batch(loop_polynomials(designed.loop_parts).take([0]), damping=False)
    a = designed.closed_loop
    assert f.iso_peak_sensitivity[0] == pytest.approx(a.iso_peak_sensitivity, rel=1e-9)
    assert f.peak_sensitivity[0] == pytest.approx(a.peak_sensitivity, rel=1e-9)
    assert f.zone[0] == a.iso14839_zone


def test_one_feedback_path_has_one_sensitivity():
    # the CDM PD cascade without observer, DOB or zero-current loop reads only the gap: the
    # sensitivity at the sensor is the one at the current command
    a = design(load_config(CONFIGS / "ahmed2016-pd.toml")).closed_loop
    assert a.iso_peak_sensitivity == pytest.approx(a.peak_sensitivity, rel=1e-9)


def test_design_json_states_both_points():
    data = json.loads(run_cli("design", str(CONFIGS / "rickwaertz2021.toml"), "--json").stdout)
    loop = data["closed_loop"]
    assert loop["loop_broken_at"] == "i_ref"
    assert loop["iso_peak_sensitivity"] == pytest.approx(3.112, abs=5e-4)
    assert loop["peak_sensitivity"] == pytest.approx(3.068, abs=5e-4)
    assert loop["iso14839_zone"] == "B"
    assert loop["iso_sensitivity_at"].startswith("gap sensor")
