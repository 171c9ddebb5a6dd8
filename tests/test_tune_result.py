"""What a tuned config goes on to meet: ``levtune check`` with its [envelope] active (the grid,
the tolerance corners and the Monte Carlo units), ``levtune simulate --monte-carlo`` at
min_yield, and ``levtune export-header``, whose header runs on the Cortex-M7 (QEMU) bit for bit
as the Python reference of the tuned controllers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import CONFIGS, run_cli
from pil import build_and_run, parse_float32_lines, require
from slow import split
from test_pil_controllers import driver, expected, pil_inputs

from levtune.config import load_config
from levtune.firmware import controllers
from levtune.pipeline.run import design

QUICK = "\n[tune]\npopulation = 8\ngenerations = 10\nrounds = 2\n"
STEP = '\n[[simulate.scenario]]\nkind = "step"\nstep = "0.1 mm"\nduration = "0.2 s"\n'
ENVELOPES = {  # the paper's operating range; the thesis actuators' payload and part tolerances
    "rickwaertz2021": ("payload = [0.0, 2.0]\ngap = [0.9e-3, 1.3e-3]\ntemperature = [20.0, 60.0]\n", 2.5),
    "ahmed2016-pd": ("payload = [0.0, 0.05]\n", None),
    "ahmed2016-observer-dob": ("payload = [0.0, 0.05]\n", None),
    "ahmed2016-sensorless": ("payload = [0.0, 0.05]\n", None),
    "ahmed2016-state-feedback": ("payload = [0.0, 0.05]\n", None),
    "ahmed2016-zero-power": ("payload = [0.0, 0.05]\n", None),
}
"""config: ([envelope] axes, the max_overshoot on its step scenario or None). The paper's limit
is what its PID meets on 90 % of the Monte Carlo units over 0 to 2 kg of payload, 20 to 60 °C
and 5 % part tolerances (the nominal step overshoots 53 %, the units' median 170 %)."""


def _config(name: str) -> str:
    axes, overshoot = ENVELOPES[name]
    text = (CONFIGS / f"{name}.toml").read_text(encoding="utf-8")
    extra = "min_yield = 0.9" + (f"\nmax_overshoot = {overshoot}" if overshoot is not None else "")
    text = text.replace("[requirements]", "[requirements]\n" + extra, 1)
    envelope = (f"\n[envelope]\n{axes}grid = 3\nsamples = 200\n[envelope.tolerances]\nresistance = 0.05\n"
                "inductance = 0.05\n")
    return text + envelope + QUICK + (STEP if overshoot is not None else "")


@pytest.fixture(scope="module")
def tuned(tmp_path_factory, request):
    cache = {}

    def get(name: str):
        if name not in cache:
            folder = tmp_path_factory.mktemp(name)
            source = folder / "in.toml"
            source.write_text(_config(name), encoding="utf-8")
            out = folder / "tuned.toml"
            result = run_cli("tune", source, "-o", out, "--json")
            cache[name] = (result, out)
        return cache[name]

    return get


AT_THEIR_LIMITS = ("ahmed2016-state-feedback", "ahmed2016-zero-power")
"""Configs whose [requirements] record their nominal design's own margins (and whose gains come
from one CDM tau, their one free key): no design meets them over any envelope, so tune ends with
exit 1 and says which requirement binds, as check then does."""


@pytest.mark.parametrize("name", split([n for n in ENVELOPES if n not in AT_THEIR_LIMITS], fast=["rickwaertz2021"]))
def test_the_tuned_config_passes_check_with_its_envelope(tuned, name):
    result, out = tuned(name)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr
    data = json.loads(result.stdout)
    assert data["feasible"] and data["check"]["passed"] and data["after"]["yield"] >= 0.9
    check = run_cli("check", out, "--format", "json")
    assert check.returncode == 0, check.stdout
    keys = {r["key"] for r in json.loads(check.stdout)[0]["results"]}
    assert {"envelope", "requirements.min_yield"} <= keys


@pytest.mark.slow
@pytest.mark.parametrize("name", AT_THEIR_LIMITS)
def test_requirements_at_the_nominal_limits_end_infeasible_over_an_envelope(tuned, name):
    result, out = tuned(name)
    assert result.returncode == 1
    data = json.loads(result.stdout)
    assert not data["feasible"] and data["after"]["binding"] and not data["check"]["passed"]
    assert run_cli("check", out).returncode == 1


def test_the_tuned_config_meets_min_yield_in_simulate_monte_carlo(tuned):
    """simulate --monte-carlo counts the units meeting the simulation requirements (the paper's
    max_overshoot on its step): tune measured the same 200 units and kept min_yield of them."""
    result, out = tuned("rickwaertz2021")
    data = json.loads(result.stdout)
    sim = run_cli("simulate", out, "--monte-carlo", "200", "--json")
    assert sim.returncode == 0, sim.stderr
    passed = json.loads(sim.stdout)["monte_carlo"]["passed"]
    assert passed >= 0.9 and passed == pytest.approx(data["after"]["time_domain"]["monte_carlo_passed"])


@pytest.mark.parametrize("target", ["cortex-m7", "host"])
def test_the_tuned_header_exports_and_runs_bit_for_bit(tuned, target, tmp_path):
    require(target)
    _, out = tuned("rickwaertz2021")
    header_path = tmp_path / "controller.h"
    exported = run_cli("export-header", out, "-o", header_path)
    assert exported.returncode == 0, exported.stdout + exported.stderr
    d = design(load_config(out))
    text = header_path.read_text(encoding="utf-8")
    for block in controllers.blocks(d).values():
        inputs = pil_inputs(d, block, seed=13)
        run = build_and_run(target, {"controller.h": text}, driver(d, block, inputs), tmp_path / block.name)
        actual = parse_float32_lines(run)
        wanted = expected(d, block, inputs)
        if target == "cortex-m7":
            np.testing.assert_array_equal(actual.view(np.uint32), wanted.view(np.uint32), err_msg=block.name)
        else:
            np.testing.assert_allclose(actual, wanted, rtol=1e-5, atol=1e-6 * float(np.max(np.abs(wanted))))
