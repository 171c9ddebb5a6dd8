"""Bad input on the thesis models and methods: one clear message naming the
file and the key, exit 2, no partial output; rule-of-thumb violations warn and exit 0."""

from __future__ import annotations

import json

import pytest
import slow
from conftest import CONFIGS, run_cli
from hypothesis import strategies as st

PD = (CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8")
OBS = (CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8")
SF = (CONFIGS / "ahmed2016-state-feedback.toml").read_text(encoding="utf-8")
ZP = (CONFIGS / "ahmed2016-zero-power.toml").read_text(encoding="utf-8")

PROFILE = """[actuator.inductance]             # Eq. 2.23, L(x) = (p1 x + p2)/(x + q1)
p1 = 0.0151                       # H
p2 = 9.267e-5                     # H m (printed 9.267e-3, ERRATA 001-1)
q1 = 0.0008391                    # m
"""
LOOPS = PD[PD.index("[current_loop]"):PD.index("[requirements]")]
ZERO_POWER_SECTION = ZP[ZP.index("[zero_power]"):ZP.index("[requirements]")]


def edit(source, *pairs):
    for old, new in pairs:
        assert old in source, old
        source = source.replace(old, new, 1)
    return source


CASES = [
    # (id, source, (old, new) edits, key named in the message, words it must contain)
    ("section-of-another-model", PD, [('model = "inductance-profile"', 'model = "c-core"')],
     "actuator.inductance", ['describes model "inductance-profile"', "[actuator.c_core]"]),
    ("missing-model-section", PD, [(PROFILE, "")], "actuator.inductance",
     ['model "inductance-profile" needs an [actuator.inductance] section']),
    ("magnet-section-on-profile", PD, [(PROFILE, PROFILE + "\n[actuator.magnet]\nremanence = 1.2\n"
                                        "relative_permeability = 1.05\nthickness = 1e-3\npole_area = 4e-4\n")],
     "actuator.magnet", ['describes model "hybrid-circuit"']),
    ("coil-inductance-twice", PD, [("resistance = 1.7 ", "inductance = 24e-3\nresistance = 1.7 ")],
     "actuator.coil.inductance", ["L(x0) of the profile"]),
    ("coefficients-and-points", PD, [("q1 = 0.0008391", "q1 = 0.0008391\npoints = [[1e-3, 0.05]]")],
     "actuator.inductance", ["not both"]),
    ("incomplete-coefficients", PD, [("q1 = 0.0008391                    # m\n", "")],
     "actuator.inductance.q1", ["missing q1"]),
    ("non-positive-L-in-range", PD, [("p1 = 0.0151 ", "p1 = -0.02  ")], "actuator.inductance",
     ["must be positive", "gap_range"]),
    ("pole-in-range", PD, [("q1 = 0.0008391 ", "q1 = -0.002    ")], "actuator.inductance", ["pole"]),
    ("too-few-points", PD, [(PROFILE, "[actuator.inductance]\npoints = [[2e-3, 0.04], [8e-3, 0.024]]\n")],
     "actuator.inductance.points", ["3 parameters"]),
    ("non-monotonic-points", PD, [(PROFILE, "[actuator.inductance]\npoints = [[2e-3, 0.04], [5e-3, 0.03], "
                                            "[8e-3, 0.035], [11e-3, 0.02]]\n")],
     "actuator.inductance.points", ["non-monotonic"]),
    ("total-current-not-positive", ZP, [("bias_current = 0.0 ", "bias_current = -4.5")],
     "actuator.bias_current", ["i0 + i_m", "positive total current"]),
    ("zero-power-without-magnet", PD, [(LOOPS, ZERO_POWER_SECTION)], "zero_power",
     ["needs a permanent magnet", "magnet_current"]),
    ("zero-power-nowhere-to-settle", ZP, [("mass = 1.165", "mass = 0.2  ")], "zero_power",
     ["nowhere to settle"]),
    ("zero-power-with-gap-loop", ZP, [("[zero_power]", "[gap_loop]\nmethod = \"state-feedback\"\n"
                                       "sample_time = 2e-3\ntau = 0.035\n\n[zero_power]")],
     "gap_loop", ["whole controller"]),
    ("state-feedback-with-current-loop", SF, [("[gap_loop]", "[current_loop]\nmethod = \"cdm\"\n"
                                               "sample_time = 2e-3\ntau = 0.01\n\n[gap_loop]")],
     "current_loop", ["centralised", "no separate current loop"]),
    ("cdm-pd-without-current-loop", PD, [(LOOPS[:LOOPS.index("[gap_loop]")], "")], "current_loop",
     ["commands a current"]),
    ("cdm-pd-without-tau", PD, [("tau = 0.05                        #", "# tau = 0.05 #")], "gap_loop.tau", ["needs tau"]),
    ("kc-on-cdm-pd", PD, [("tau = 0.05                        #", "kc = 3.5\ntau = 0.05 #")], "gap_loop.kc",
     ['read by "oscillator-pid" only']),
    ("tau-on-oscillator-pid", (CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8"),
     [("kc = 3.5", "kc = 3.5\ntau = 0.05")], "gap_loop.tau", ["CDM methods only"]),
    ("cdm-without-tau", PD, [("tau = 0.01 ", "# tau    ")], "current_loop.tau", ['method "cdm" needs tau']),
    ("wrong-number-of-gammas", PD, [("tau = 0.05                        #", "gammas = [2.5]\ntau = 0.05 #")], "gap_loop.gammas",
     ["2 stability indices"]),
    ("cdm-pi-slower-than-coil", PD, [("tau = 0.01 ", "tau = 0.05 ")], "current_loop.tau",
     ["K_P", "<= 0", "slower than the coil"]),
    ("cdm-pi-5ms-unstable-at-2ms", PD, [("tau = 0.01 ", "tau = 0.005")], "current_loop.tau",
     ["unstable as run", "4.5 T"]),
    ("separation-broken-unstable", PD, [("tau = 0.01 ", "tau = 0.02")], "current_loop.tau",
     ["unstable as run", "designs with", "< tau <", "are stable as run"]),
    ("state-feedback-tau-unstable", SF, [("tau = 0.035 ", "tau = 0.004 ")], "gap_loop.tau",
     ["unstable as run", "designs with tau > 0.01"]),
    # An observer feeds the oscillator PID's derivative path; the derivative of the
    # error is then not what it estimates.
    ("observer-on-pid-derivative-of-error", (CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8"),
     [("[zero_current]", "[observer]\ntau = 0.01\n\n[zero_current]"),
      ('derivative_on = "measurement"', 'derivative_on = "error"')], "gap_loop.derivative_on",
     ["observer's velocity", 'derivative_on = "measurement"']),
    ("dob-on-state-feedback", SF, [("[requirements]", "[dob]\ntau = 0.01\n\n[requirements]")], "dob",
     ["commands the coil voltage"]),
    ("dob-on-zero-power", ZP, [("[requirements]", "[dob]\ntau = 0.01\n\n[requirements]")], "dob",
     ["no current command"]),
    ("c-core-magnet-without-thickness", PD, [
        ('model = "inductance-profile"', 'model = "c-core"'),
        (PROFILE, "[actuator.c_core]\npole_area = 1.2e-3\ncore_length = 0.25\ncore_permeability = 2000\n"
                  "coercivity = 9e5\n")], "actuator.c_core.magnet_thickness", ["magnet_thickness"]),
    ("c-core-without-turns", PD, [
        ('model = "inductance-profile"', 'model = "c-core"'),
        (PROFILE, "[actuator.c_core]\npole_area = 1.2e-3\ncore_length = 0.25\ncore_permeability = 2000\n"),
        ("turns = 400 ", "# turns    ")], "actuator.coil.turns", ["needs actuator.coil.turns"]),
    ("linearized-positive-stiffness", PD, [
        ('model = "inductance-profile"', 'model = "linearized"'),
        (PROFILE, "[actuator.linearized]\nk_i = 4.84\nk_x = 2590\ninductance = 24.1e-3\n")],
     "actuator.linearized.k_x", ["must be negative"]),
    ("linearized-zero-power-without-magnet", ZP, [
        ('model = "inductance-profile"', 'model = "linearized"'),
        (ZP[ZP.index("[actuator.inductance]"):ZP.index("[actuator.coil]")],
         "[actuator.linearized]\nk_i = 5.35\nk_x = -2850\ninductance = 25.2e-3\n\n")],
     "zero_power", ["needs a permanent magnet"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_message(tmp_path, case):
    _, source, pairs, key, words = case
    config = tmp_path / "actuator.toml"
    config.write_text(edit(source, *pairs), encoding="utf-8")
    out = tmp_path / "design.toml"
    result = run_cli("design", config, "--output", out)
    assert result.returncode == 2, (result.stdout[-500:], result.stderr)
    assert "Traceback" not in result.stderr and result.stdout == ""
    message = result.stderr.strip()
    assert message.startswith(f"error: {config}"), message
    assert f": {key}: " in message or f"\n  {key}: " in message, message  # a line per problem
    for word in words:
        assert word in message, message
    assert len(message.splitlines()) <= 2 or len(message) < 500, message
    assert not out.exists() and not list(tmp_path.glob(".design.toml.*"))


WARNINGS = [
    # (id, source, edits, words in a warning)
    # 0.5 ms sampling, so that the rule, not the sampling, is what is violated.
    ("tau-c-far-below-tau", PD, [("tau = 0.01 ", "tau = 0.003"), ("sample_time = 2e-3 ", "sample_time = 5e-4 "),
                                 ("sample_time = 2e-3 ", "sample_time = 5e-4 ")],
     ["current_loop.tau", "0.06 x gap_loop.tau (far below it)", "bandwidth separation"]),
    ("tau-c-too-close-to-tau", PD, [("tau = 0.01 ", "tau = 0.016"), ("sample_time = 2e-3 ", "sample_time = 5e-4 "),
                                    ("sample_time = 2e-3 ", "sample_time = 5e-4 ")],
     ["current_loop.tau", "(too close to it)"]),
    ("tau-c-below-4.5-T", PD, [("tau = 0.01 ", "tau = 0.008")], ["shorter than 4.5 T", "lightly damped"]),
    ("observer-too-slow", OBS, [("tau = 0.012 ", "tau = 0.025 ")], ["observer.tau", "0.4 x gap_loop.tau"]),
    ("dob-too-slow", OBS, [("tau = 0.01                        # s, tau_Q", "tau = 0.025 # s, tau_Q")],
     ["dob.tau", "Eq. 4.21"]),
    ("gamma-above-its-limit", PD, [("tau = 0.05                        #", "gammas = [2.5, 3.0]\ntau = 0.05 #")], []),
    ("bias-omitted-is-solved", PD, [("bias_current = 4.7 ", "# bias_current    ")], []),
]


@pytest.mark.parametrize("case", WARNINGS, ids=[c[0] for c in WARNINGS])
def test_rule_violations_warn_and_exit_zero(tmp_path, case):
    name, source, pairs, words = case
    config = tmp_path / "actuator.toml"
    config.write_text(edit(source, *pairs).split("[requirements]")[0], encoding="utf-8")
    result = run_cli("design", config, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    warnings = data["warnings"]
    for word in words:
        assert any(word in w for w in warnings), (word, warnings)
        assert word in result.stderr
    if name == "gamma-above-its-limit":
        # Sec. 3.1.2: gamma_2 = 3 > gamma_2* = 0.4 (Eq. 3.8) is no stability-limit warning
        # (tau_D = 1/a_2 = tau/(gamma_1 gamma_2)); gamma_2 = 0.4 sits on the limit (tau_D = tau,
        # k_D = 0): a warning from the rules, and refused as run.
        assert not any("stability limit" in w for w in warnings)
        assert data["gap_loop"]["tau_d"] == pytest.approx(0.05 / 7.5, rel=1e-9)
        at_limit = tmp_path / "limit.toml"
        at_limit.write_text(edit(source, ("tau = 0.05                        #", "gammas = [2.5, 0.4]\ntau = 0.05 #")), encoding="utf-8")
        from levtune.config import load_config
        from levtune.pipeline.parts import assemble
        from levtune.pipeline.verdicts import rule_warnings

        config = load_config(at_limit)
        rules = rule_warnings(config, assemble(config))
        assert any(w.startswith("gap_loop.gammas:") and "gamma_2 = 0.4 (limit 0.4)" in w for w in rules), rules
        limit = run_cli("design", at_limit)
        assert limit.returncode == 2 and "unstable as run" in limit.stderr
    if name == "bias-omitted-is-solved":
        # The force balance is solved (4.72 A, ERRATA 001-9) and the note says so.
        op = data["operating_point"]
        assert op["bias_current_source"] == "force balance" and op["equilibrium"] is True
        assert op["bias_current"] == pytest.approx(4.72, rel=0.01)
        assert "note: actuator.bias_current omitted" in result.stderr


LINEARIZED_THESIS_DESIGNS = dict(
    mass=st.floats(0.2, 10.0), k_i=st.floats(1.0, 40.0), k_x=st.floats(-2e4, -200.0), L=st.floats(5e-3, 0.2),
    tau=st.floats(0.01, 0.2), tau_c=st.floats(0.003, 0.05), kind=st.sampled_from(["cdm-pd", "state-feedback", "zero-power"]))


@pytest.mark.parametrize("examples", slow.examples(8, 25))
def test_thesis_designs_are_stable_or_refused(examples):
    slow.run_examples(_thesis_designs_are_stable_or_refused, examples, LINEARIZED_THESIS_DESIGNS)


def _thesis_designs_are_stable_or_refused(mass, k_i, k_x, L, tau, tau_c, kind):
    # Property (DESIGN.md, Tests): over the valid parameter space a thesis design is either
    # stable as run or refused with a ConfigError; no other exception escapes.
    from levtune.config import parse_config
    from levtune.errors import ConfigError
    from levtune.pipeline.run import design

    loops = {
        "cdm-pd": f'[current_loop]\nmethod = "cdm"\nsample_time = 2e-3\ntau = {tau_c!r}\n\n'
                  f'[gap_loop]\nmethod = "cdm-pd"\nsample_time = 2e-3\ntau = {tau!r}\n',
        "state-feedback": f'[gap_loop]\nmethod = "state-feedback"\nsample_time = 2e-3\ntau = {tau!r}\n',
        "zero-power": f'[zero_power]\nmethod = "state-feedback-integral"\nsample_time = 2e-3\ntau = {tau!r}\n',
    }[kind]
    text = f"""
[actuator]
name = "property"
model = "linearized"
mass = {mass!r}
gap = 5e-3
gap_range = [1e-3, 10e-3]
bias_current = 0.0
[actuator.linearized]
k_i = {k_i!r}
k_x = {k_x!r}
inductance = {L!r}
magnet_current = 3.0
[actuator.coil]
resistance = 1.5
[drive]
dc_link = 45.0
pwm_frequency = 500.0
current_limits = [-5.0, 5.0]
{loops}
"""
    try:
        d = design(parse_config(text))
    except ConfigError as exc:
        assert exc.key and exc.message
        return
    assert d.closed_loop.stable


@pytest.mark.parametrize("config, changes", [
    (CONFIGS / "rickwaertz2021.toml", {"current_loop.applied_kp": 20.0}),
    (CONFIGS / "ahmed2016-pd.toml", {"current_loop.method": "magnitude-optimum", "current_loop.tau": None,
                                     "current_loop.applied_kp": 500.0}),
], ids=["paper-cascade", "cdm-cascade"])
def test_an_unstable_magnitude_optimum_current_loop_is_refused_alike_in_every_cascade(config, changes):
    # One design route, one refusal: the current loop on its own, its gains, its rate and delay,
    # how far outside the unit circle, and the knob; the key is the value to change.
    from conftest import config_variant_of

    from levtune.errors import UnstableDesignError
    from levtune.pipeline.run import design

    with pytest.raises(UnstableDesignError) as refused:
        design(config_variant_of(config, **changes))
    assert refused.value.key == "current_loop.applied_kp"
    message = refused.value.message
    kp = changes["current_loop.applied_kp"]
    assert message.startswith(f"the discrete current loop, PI (kp {kp:g} Ohm, tn "), message
    assert "with one sample of delay, is unstable as run (largest |z| = " in message
    assert message.endswith("); lower applied_kp"), message
