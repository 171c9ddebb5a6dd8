"""``levtune tune``: tuned designs meet their goals (``levtune check`` on the written config, and
``levtune design`` of it prints what tune judged), the optimum against a brute-force grid,
infeasible goals reported and never "tuned", bad bounds refused, and the same seed giving the same
bytes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import CONFIGS, run_cli
from slow import split
from levtune.config import parse_config
from levtune.pipeline.parts import assemble
from levtune.tuning import judge as jd
from levtune.tuning.parameters import Parameter, free_parameters, point_values, with_values
from levtune.tuning.search import tune

PAPER = (CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8")
QUICK = "\n[tune]\npopulation = 8\ngenerations = 10\nrounds = 2\n"
"""A short search for tests: the goals hold long before the budget of a real tune is used."""


def _with(text: str, extra: str) -> str:
    return text + "\n" + extra


def _tuned(tmp_path, text: str, *args):
    config = tmp_path / "in.toml"
    config.write_text(text, encoding="utf-8")
    out = tmp_path / "tuned.toml"
    result = run_cli("tune", config, "-o", out, "--json", *args)
    return result, out


def test_paper_tune_meets_the_requirements_and_check_passes(tmp_path):
    result, out = _tuned(tmp_path, PAPER + QUICK)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["feasible"] and data["after"]["violation"] == 0.0
    assert data["after"]["worst"]["peak_sensitivity"] < 0.8 * data["before"]["worst"]["peak_sensitivity"]
    check = run_cli("check", out)
    assert check.returncode == 0, check.stdout + check.stderr
    assert data["check"]["passed"] and data["check"]["failures"] == []
    assert data["check"]["checks"] == len(json.loads(run_cli("check", out, "--format", "json").stdout)[0]["results"])
    # what tune judged is what design of the written config prints
    design = json.loads(run_cli("design", out, "--json").stdout)
    loop = design["closed_loop"]
    assert loop["peak_sensitivity"] == pytest.approx(data["after"]["worst"]["peak_sensitivity"], rel=1e-9)
    assert loop["phase_margin_deg"] == pytest.approx(data["after"]["worst"]["phase_margin_deg"], rel=1e-9)


STEP_SCENARIO = '\n[[simulate.scenario]]\nkind = "step"\nstep = "0.1 mm"\nduration = "0.2 s"\n'


def _requirement(text: str, line: str) -> str:
    """The paper config with ``line`` added to its [requirements] (a key it sets already replaced)."""
    import re

    key = line.split("=")[0].strip()
    text = re.sub(rf"(?m)^{key} *=.*$", "", text)
    return text.replace("step_gap = 0.1e-3", line + "\nstep_gap = 0.1e-3", 1)


# ~20 s (every time-domain round runs out): slow; the default run keeps the time-domain rounds
# (the next test) and the infeasible end with exit 1 (a merely very hard requirement)
@pytest.mark.slow
def test_an_unreachable_time_domain_goal_is_searched_for_then_named_with_exit_1(tmp_path):
    """max_overshoot is a goal of the search (the time-domain rounds lower the step's overshoot
    on the nonlinear plant from the frequency-domain optimum's), but 0.1 % is out of reach of
    this loop: tune ends infeasible with max_overshoot binding, and check on the written best
    compromise fails that key alone."""
    text = _requirement(PAPER, "max_overshoot = 0.001") + STEP_SCENARIO + QUICK
    result, out = _tuned(tmp_path, text)
    assert result.returncode == 1, result.stderr
    data = json.loads(result.stdout)
    assert not data["feasible"] and data["after"]["binding"] == "max_overshoot"
    assert data["runs"][0]["time_domain_rounds"] >= 1
    assert data["after"]["time_domain"]["overshoot"] < data["before"]["time_domain"]["overshoot"]
    assert [f["key"] for f in data["check"]["failures"]] == ["requirements.max_overshoot"]
    assert out.exists() and run_cli("check", out).returncode == 1
    table = run_cli("tune", tmp_path / "in.toml")
    assert table.returncode == 1
    assert "binding: max_overshoot" in table.stdout and "levtune check fails the tuned config" in table.stdout


@pytest.mark.parametrize("case", split(
    [('max_step_current = "1.05 A"', "step_current"), ("min_voltage_reserve = 0.96", "voltage_reserve")],
    fast=[('max_step_current = "1.05 A"', "step_current")]))
def test_a_time_domain_goal_the_frequency_optimum_misses_is_met_by_the_search(tmp_path, case):
    """The frequency-domain optimum of the paper loop takes 1.10 A on the 0.1 mm step of the
    nonlinear plant and leaves a 95.8 % voltage reserve; asking 1.05 A (or a 96 % reserve), the
    time-domain rounds find a design that meets it and every frequency-domain goal, and levtune
    check passes it."""
    line, measured = case
    result, out = _tuned(tmp_path, _requirement(PAPER, line) + QUICK)
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads(result.stdout)
    assert data["feasible"] and data["check"]["passed"] and data["runs"][0]["time_domain_rounds"] >= 1
    limit = parse_config(out.read_text(encoding="utf-8")).requirements
    if measured == "step_current":
        assert data["after"]["time_domain"]["step_current"] <= limit.max_step_current
    else:
        assert data["after"]["time_domain"]["voltage_reserve"] >= limit.min_voltage_reserve
    assert run_cli("check", out).returncode == 0


@pytest.mark.parametrize("line", ['max_step_current = "1.2 A"', 'max_step_current = "1.5 A"',
                                  "min_voltage_reserve = 0.96", "max_overshoot = 0.5"])
def test_the_time_domain_verdict_is_checks(line):
    """judge_time_domain fails a goal exactly where levtune check fails it (the paper design)."""
    from levtune.commands.check import check_config
    from levtune.tuning.timedomain import judge_time_domain

    config = parse_config(_requirement(PAPER, line) + STEP_SCENARIO)
    key = line.split("=")[0].strip()
    failing = {r.key.removeprefix("requirements.") for r in check_config(config) if r.status != "pass"}
    td = judge_time_domain(config)
    assert (td.shortfall[key] > 0) == (key in failing)
    assert {k for k, v in td.shortfall.items() if v > 0} <= failing | {"step_gap"}


def test_the_written_config_keeps_its_comments_and_notes_the_old_values(tmp_path):
    result, out = _tuned(tmp_path, PAPER + QUICK)
    text = out.read_text(encoding="utf-8")
    assert "# magnetic circuit of paper 000 Sec. 2" in text  # an unchanged line's comment
    line = next(line for line in text.splitlines() if line.startswith("kc ="))
    assert "tuned by levtune tune, was 3.5; c = 3.5 k_delta (Table 2)" in line
    assert parse_config(text).gap_loop.kc == json.loads(result.stdout)["after"]["values"]["gap_loop.kc"]


def test_the_same_seed_gives_the_same_bytes(tmp_path):
    first, _ = _tuned(tmp_path, PAPER + QUICK, "--seed", "5")
    second, _ = _tuned(tmp_path, PAPER + QUICK, "--seed", "5")
    assert first.stdout == second.stdout


def test_tune_finds_the_optimum_of_a_brute_force_grid():
    """Two free parameters (K_c, T_N/T_V) on the paper actuator: a 60 x 60 grid of candidates,
    judged by the same engine, gives the best feasible worst-case Ms; tune's is within 1 %."""
    bounds = '[tune.bounds]\n"gap_loop.kc" = [2.5, 8.0]\n"gap_loop.tn_over_tv" = [3.0, 40.0]\n'
    text = PAPER + "\n[tune]\npopulation = 12\ngenerations = 30\nrounds = 1\n" + bounds
    config = parse_config(text)
    result = tune(config, seed=0)
    assert result.feasible
    params, _ = free_parameters(config, assemble(config))
    u = np.linspace(0.0, 1.0, 60)
    X = np.array([(a, b) for a in u for b in u])
    configs = [with_values(config, point_values(params, x)) for x in X]
    j = jd.judge(config, jd.designs(configs), jd.point_sets(config), {"nominal": np.array([0])},
                 "peak_sensitivity", damping=True)
    best = np.min(np.where(j.violation == 0.0, j.objective, np.inf))
    assert np.isfinite(best)
    assert result.best.after.objective <= best * 1.01


def test_a_requirement_beyond_the_delay_bound_is_refused_with_the_bound(tmp_path):
    """At 10 ms gap sampling the paper actuator's unstable pole (98 1/s) gives every controller
    Ms >= e^(p tau) - 1 = 1.67: asking Ms <= 1.3 is refused before any search."""
    text = PAPER.replace("sample_time = 1e-3                # s (Table 2)", "sample_time = 10e-3")
    text = text.replace("max_peak_sensitivity = 3.1 ", "max_peak_sensitivity = 1.3 ")
    result, out = _tuned(tmp_path, text + QUICK)
    assert result.returncode == 1
    data = json.loads(result.stdout)
    assert not data["feasible"] and "Ms >= 1.67" in data["proof"] and "e^(p tau)" in data["proof"]
    assert data["delay_bound"]["min_peak_sensitivity"] == pytest.approx(np.exp(97.95 * 10.05e-3) - 1, rel=1e-3)
    assert data["runs"] == [] and not out.exists()


@pytest.mark.slow
def test_a_merely_very_hard_requirement_ends_with_the_best_compromise(tmp_path):
    text = PAPER.replace('min_phase_margin = "20 deg"', 'min_phase_margin = "80 deg"')
    result, out = _tuned(tmp_path, text + QUICK)
    assert result.returncode == 1
    data = json.loads(result.stdout)
    assert not data["feasible"] and data["proof"] is None
    assert data["after"]["binding"] == "min_phase_margin"
    assert data["after"]["worst"]["phase_margin_deg"] > data["before"]["worst"]["phase_margin_deg"]
    text_out = run_cli("tune", tmp_path / "in.toml")
    assert "no design within the bounds meets every requirement" in text_out.stdout
    assert "binding: min_phase_margin" in text_out.stdout
    # each structural option re-tuned from the best compromise, and what it gives
    options = {o["option"]: o for o in data["options"]}
    assert list(options) == ["faster gap sample time", "observer", "shorter derivative filter", "bounds x2"]
    assert options["faster gap sample time"]["change"] == "gap_loop.sample_time = 0.5 ms"
    assert options["observer"]["change"].startswith("[observer] tau = ")
    for o in options.values():
        assert o["refused"] is None and o["after"]["binding"] == "min_phase_margin"
    assert options["bounds x2"]["after"]["violation"] <= data["after"]["violation"] * (1 + 1e-6)
    assert "structural options" in text_out.stdout and "[tune.bounds]" in text_out.stdout


@pytest.mark.slow
def test_a_structural_option_that_cannot_be_made_says_why(tmp_path):
    """A gap noise of 10 um is out of reach of the sensorless loop at 2 ms: at 1 ms (its current
    loop halved too, to keep a whole number of current samples per gap sample) the noise falls
    most; it has an observer already, and its CDM PD no derivative-filter key."""
    text = (CONFIGS / "ahmed2016-sensorless.toml").read_text(encoding="utf-8")
    text = text.replace('max_gap_noise = "50 um"', 'max_gap_noise = "10 um"')
    result, _ = _tuned(tmp_path, text + QUICK)
    assert result.returncode == 1
    data = json.loads(result.stdout)
    options = {o["option"]: o for o in data["options"]}
    faster = options["faster gap sample time"]
    assert faster["change"] == "gap_loop.sample_time = 1 ms, current_loop.sample_time = 1 ms"
    assert faster["after"]["binding"] == "max_gap_noise"
    assert faster["after"]["violation"] < 0.5 * data["after"]["violation"]
    assert options["observer"]["refused"] == "observer: the config has an [observer] already"
    assert options["shorter derivative filter"]["refused"].startswith("gap_loop.derivative_filter_n: ")
    assert options["bounds x2"]["after"]["binding"] is not None


def test_the_observer_option_on_a_loop_without_a_crossover_is_refused_naming_the_key():
    """A coil of 1 uH leaves the tuned paper loop without a gain crossover: the observer option
    has no crossover to place its time constant by, and says so (a NaN tau was an internal
    error)."""
    from levtune.errors import ConfigError
    from levtune.tuning.options import with_observer

    text = (CONFIGS / "rickwaertz2021-tuned.toml").read_text(encoding="utf-8")
    config = parse_config(text.replace("inductance = 389e-6 ", "inductance = 1e-6 "))
    with pytest.raises(ConfigError) as err:
        with_observer(config)
    assert err.value.key == "observer.tau" and "no gain crossover" in err.value.message


@pytest.mark.parametrize("bounds, key, words", [
    ('"gap_loop.kc" = [5.0, 3.0]', "tune.bounds.gap_loop.kc", "must rise"),
    ('"gap_loop.kc" = [2.5, 2e4]', "tune.bounds.gap_loop.kc", "not a valid gap_loop.kc"),
    ('"observer.tau" = [0.001, 0.01]', "tune.bounds.observer.tau", "has no observer.tau"),
    ('"gap_loop.mass" = [1, 2]', "tune.bounds.gap_loop.mass", "cannot tune"),
    ('"gap_loop.kc" = [3.0]', "tune.bounds.gap_loop.kc", "[low, high]"),
    ('"current_loop.applied_tn" = ["1 ms", "2 kg"]', "tune.bounds.current_loop.applied_tn", "not a valid"),
])
def test_bad_bounds_are_refused_naming_the_key(tmp_path, bounds, key, words):
    result, out = _tuned(tmp_path, PAPER + "\n[tune.bounds]\n" + bounds + "\n")
    assert result.returncode == 2
    assert key in result.stderr and words in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists() and result.stdout == ""


def test_offered_sample_times_are_each_tuned_and_reported(tmp_path):
    bounds = '[tune.bounds]\n"gap_loop.kc" = [2.5, 8.0]\n"gap_loop.sample_time" = ["1 ms", "500 us"]\n'
    result, out = _tuned(tmp_path, PAPER + QUICK + bounds)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert [r["sample_times"]["gap_loop.sample_time"] for r in data["runs"]] == [1e-3, 5e-4]
    chosen = data["sample_times"]["gap_loop.sample_time"]
    assert parse_config(out.read_text(encoding="utf-8")).gap_loop.sample_time == chosen
    best = min(r["after"]["objective"] for r in data["runs"] if r["after"]["feasible"])
    assert data["after"]["objective"] == best


def test_default_parameters_follow_the_controller_kind():
    paper = parse_config(PAPER)
    keys = [p.key for p in free_parameters(paper, assemble(paper))[0]]
    assert keys == ["gap_loop.kc", "gap_loop.tn_over_tv", "gap_loop.derivative_filter_n",
                    "current_loop.applied_kp", "current_loop.applied_tn", "zero_current.gain"]
    dob = parse_config((CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8"))
    keys = [p.key for p in free_parameters(dob, assemble(dob))[0]]
    assert keys == ["gap_loop.tau", "current_loop.tau", "observer.tau", "dob.tau"]
    p = Parameter("gap_loop.kc", 2.0, 8.0, 3.5)
    assert p.value(p.unit(3.5)) == pytest.approx(3.5, rel=1e-14) and p.value(0.5) == pytest.approx(4.0)


ENVELOPE = """
[envelope]
payload = [0.0, 2.0]
gap = [0.9e-3, 1.3e-3]
temperature = [20.0, 60.0]
grid = 3
samples = 300
[envelope.tolerances]
resistance = 0.05
inductance = 0.05
"""


def test_over_the_envelope_every_grid_point_holds_and_the_yield_is_met(tmp_path):
    text = PAPER.replace("[requirements]", "[requirements]\nmin_yield = 0.95", 1) + ENVELOPE + QUICK
    result, out = _tuned(tmp_path, text)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["before"]["yield"] < 0.95 <= data["after"]["yield"]
    check = run_cli("check", out)
    assert check.returncode == 0, check.stdout + check.stderr


@pytest.mark.parametrize("name", ["ahmed2016-pd", "ahmed2016-observer-dob", "ahmed2016-sensorless"])
def test_thesis_configs_tune_and_pass_check(tmp_path, name):
    text = (CONFIGS / f"{name}.toml").read_text(encoding="utf-8") + QUICK
    result, out = _tuned(tmp_path, text)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["after"]["worst"]["peak_sensitivity"] < data["before"]["worst"]["peak_sensitivity"]
    assert run_cli("check", out).returncode == 0


TUNE_TABLE = {  # config: (before PM, before Ms, tuned PM, tuned Ms) as the thesis table of docs/tune.md prints them
    "ahmed2016-pd": (8.2, 7.39, 15.6, 3.98),
    "ahmed2016-observer-dob": (13.1, 6.11, 18.6, 3.21),
    "ahmed2016-sensorless": (11.4, 8.21, 15.1, 3.85),
    "ahmed2016-state-feedback": (27.3, 2.15, 27.5, 2.14),
    "ahmed2016-zero-power": (20.0, 2.88, 20.5, 2.81),
    "rickwaertz2021": (21.1, 3.07, 41.0, 1.61),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", TUNE_TABLE)
def test_the_documented_tune_figures(name):
    """docs/tune.md's before/after figures of `levtune tune CONFIG` at the nominal point: before is
    design's (to the printed digits); after is a search result, deterministic in the seed but
    steered by the CPU's last digits, so it holds to 5 % (and the tuned design is feasible)."""
    import re

    from conftest import docs_page

    page = docs_page("tune.md")
    before_pm, before_ms, after_pm, after_ms = TUNE_TABLE[name]
    if name != "rickwaertz2021":
        row = next(line for line in page.splitlines() if line.startswith(f"| `{name}` |"))
        assert re.findall(r"PM ([\d.]+)°, Ms ([\d.]+)", row)[:2] == [(f"{before_pm}", f"{before_ms}"),
                                                               (f"{after_pm}", f"{after_ms}")]
    result = tune(parse_config((CONFIGS / f"{name}.toml").read_text(encoding="utf-8")), seed=0)
    before, after = result.best.before, result.best.after
    assert before.worst["phase_margin_deg"] == pytest.approx(before_pm, abs=0.051)
    assert before.worst["peak_sensitivity"] == pytest.approx(before_ms, rel=0.01)
    assert after.feasible
    assert after.worst["phase_margin_deg"] == pytest.approx(after_pm, rel=0.05)
    assert after.worst["peak_sensitivity"] == pytest.approx(after_ms, rel=0.05)


def test_the_disturbance_objective_lowers_the_iae_of_a_load_step(tmp_path):
    """objective = "disturbance_rejection": the IAE of the gap after a step force of 10 % of the
    weight at the nominal point, minimised with every requirement held; check passes the result."""
    result, out = _tuned(tmp_path, PAPER + QUICK.replace("[tune]\n", '[tune]\nobjective = "disturbance_rejection"\n'))
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads(result.stdout)
    before, after = data["before"]["worst"]["disturbance_iae"], data["after"]["worst"]["disturbance_iae"]
    assert data["objective"] == "disturbance_rejection" and after < 0.7 * before
    assert data["after"]["objective"] == pytest.approx(after, rel=1e-12)
    assert run_cli("check", out).returncode == 0


@pytest.mark.slow
def test_the_gap_noise_objective_lowers_the_gap_noise(tmp_path):
    """objective = "gap_noise" on the sensorless config (the estimate's noise from its current
    noise): the gap's noise std as check computes it falls."""
    text = (CONFIGS / "ahmed2016-sensorless.toml").read_text(encoding="utf-8")
    result, out = _tuned(tmp_path, text + QUICK.replace("[tune]\n", '[tune]\nobjective = "gap_noise"\n'))
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads(result.stdout)
    before, after = data["before"]["worst"]["gap_noise_std"], data["after"]["worst"]["gap_noise_std"]
    assert after < before
    design = json.loads(run_cli("design", out, "--json").stdout)
    assert design["noise"]["as_run"]["gap"] == pytest.approx(after, rel=1e-9)


def test_the_gap_noise_objective_without_sensor_noise_is_refused_naming_the_key(tmp_path):
    result, out = _tuned(tmp_path, PAPER + '\n[tune]\nobjective = "gap_noise"\n')
    assert result.returncode == 2 and "tune.objective" in result.stderr and "sensors.gap.noise" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists() and result.stdout == ""


def test_a_requirement_below_bodes_sensitivity_integral_is_refused_with_the_number(tmp_path):
    """At 10 ms gap sampling the paper plant's unstable pole lies at |z| = 2.63 (the current loop
    lifted to the gap-loop rate; e^(p dt) = 2.66 for the mechanics alone): Bode's integral, over
    the finite band of a sampled loop, gives every stabilising controller Ms >= 2.63, where the
    delay bound gives 1.67. With the current loop not tuned (the plant's pole fixed) Ms <= 2.2 is
    refused before any search; with it tuned the bound is shown, not taken as a proof."""
    text = PAPER.replace("sample_time = 1e-3                # s (Table 2)", "sample_time = 10e-3")
    text = text.replace("max_peak_sensitivity = 3.1 ", "max_peak_sensitivity = 2.2 ")
    gap_only = '[tune.bounds]\n"gap_loop.kc" = [2.5, 8.0]\n"gap_loop.tn_over_tv" = [3.0, 40.0]\n'
    result, out = _tuned(tmp_path, text + QUICK + gap_only)
    assert result.returncode == 1
    data = json.loads(result.stdout)
    bound = data["sensitivity_bound"]
    assert bound["proof"] and bound["min_peak_sensitivity"] == pytest.approx(2.629, rel=1e-3)
    assert bound["sample_time"] == pytest.approx(10e-3)
    assert data["delay_bound"]["min_peak_sensitivity"] < 2.2 < bound["min_peak_sensitivity"]
    assert "Ms >= prod |z_i| = 2.629" in data["proof"] and "Sung & Hara" in data["proof"]
    assert data["runs"] == [] and not out.exists()
    from levtune.tuning.limits import sensitivity_integral_bound

    config = parse_config(text)
    free = sensitivity_integral_bound(assemble(config).loop, proof=False)
    assert free.refutes(config.requirements) == ""


def test_bodes_bound_is_the_product_of_the_unstable_open_loop_poles():
    """The plant's unstable poles as run are the open loop's (its characteristic polynomial), and
    the tuned paper loop's sensitivity over the band keeps the integral: (dt/pi) int ln|S| dw =
    ln prod |z_i| (Sung & Hara 1988), to the quadrature's accuracy."""
    from levtune.loop import assembly, batch
    from levtune.tuning.limits import sensitivity_integral_bound

    loop = assemble(parse_config((CONFIGS / "rickwaertz2021-tuned.toml").read_text(encoding="utf-8"))).loop
    bound = sensitivity_integral_bound(loop, proof=True)
    polys = batch.loop_polynomials(loop)
    z = np.roots(np.asarray(polys.open, dtype=float).ravel()) + 1.0
    assert np.prod(np.abs(z[np.abs(z) > 1 + 1e-6])) == pytest.approx(bound.peak_sensitivity, rel=1e-9)
    model = assembly.as_run_model(loop)
    w = np.linspace(0.0, np.pi / model.dt, 400001)
    log_s = -np.log(np.abs(1.0 + model.loop_gain(w[1:])))
    integral = np.trapezoid(np.concatenate([[log_s[0]], log_s]), w) * model.dt / np.pi
    assert integral == pytest.approx(np.log(bound.peak_sensitivity), abs=2e-3)


@pytest.mark.slow
def test_the_plot_shows_the_search_and_the_loop_before_and_after(tmp_path, monkeypatch):
    """--plot: four panels (the search per generation with the worst constraint, |S|, |L| and
    arg L before and after); the history records what binds the best of each generation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from levtune.report import tune as report

    config = parse_config(PAPER.replace('min_phase_margin = "20 deg"', 'min_phase_margin = "55 deg"') + QUICK)
    result = tune(config, seed=0)
    bindings = {h[3] for h in result.best.history}
    assert "min_phase_margin" in bindings and all(len(h) == 4 for h in result.best.history)
    figures = []
    monkeypatch.setattr(plt, "close", lambda fig: figures.append(fig))
    path = tmp_path / "tune.png"
    report.plot(config, result, path)
    assert path.stat().st_size > 10_000
    (fig,) = figures
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any("|S|" in label for label in labels) and any("|L|" in label for label in labels)
    assert any("arg L" in label for label in labels) and any("worst constraint" in label for label in labels)
    legends = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert "min_phase_margin" in legends and "before" in legends and "after" in legends


def test_offered_periods_alone_and_a_combination_the_config_rules_refuse(tmp_path):
    """[tune.bounds] offering only periods leaves nothing to search: each offered period's
    closed-form design is judged. A current-loop period longer than the gap loop's is refused as
    the config would refuse it ("no design" in the table), never an internal error."""
    bounds = '[tune.bounds]\n"current_loop.sample_time" = ["50 us", "2 ms"]\n'
    result, out = _tuned(tmp_path, PAPER + QUICK + bounds)
    assert result.returncode == 0, result.stderr
    runs = json.loads(result.stdout)["runs"]
    refused = [r for r in runs if r["refused"]]
    assert len(runs) == 2 and len(refused) == 1
    assert refused[0]["refused"].startswith("gap_loop.sample_time:") and "integer multiple" in refused[0]["refused"]
    assert refused[0]["sample_times"] == {"current_loop.sample_time": 2e-3}
