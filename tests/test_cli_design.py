"""`levtune design`, `schema`, `init` as a user runs them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib

import pytest
from conftest import PAPER_CONFIG, run_cli, run_cli_subprocess

LOOP_KEYS = {"stable", "poles", "dominant", "phase_margin_deg", "gain_margin_lower_db",
             "gain_margin_upper_db", "delay_margin_s", "peak_sensitivity", "iso14839_zone",
             "kc_stability_limit", "kc_stability_interval"}


@pytest.fixture(scope="module")
def design_json():
    result = run_cli("design", PAPER_CONFIG, "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_json_has_the_contract_keys(design_json):
    d = design_json
    assert {"gap", "bias_current", "holding_current", "force", "weight", "k_i", "k_x",
            "open_loop_pole", "zero_current_gap"} <= set(d["operating_point"])
    assert {"method", "kp", "tn", "ki", "applied"} <= set(d["current_loop"])
    assert {"kp", "tn"} <= set(d["current_loop"]["applied"])
    assert {"method", "kc", "k_pid", "tn", "tv", "c", "d", "target_zeta", "target_f0",
            "target_fd"} <= set(d["gap_loop"])
    assert set(d["zero_current"]) >= {"gain"}
    for key in ("closed_loop", "closed_loop_paper", "closed_loop_continuous"):
        assert LOOP_KEYS <= set(d[key]), key
        assert {"zeta", "fn", "fd"} <= set(d[key]["dominant"])


def test_json_values_are_si_and_match_table2(design_json):
    d = design_json
    assert d["gap_loop"]["k_pid"] == pytest.approx(-11530, rel=0.01)
    assert d["current_loop"]["kp"] == pytest.approx(1.945, rel=0.01)
    assert d["current_loop"]["applied"] == pytest.approx({"kp": 1.0, "tn": 1.5e-3, "ki": 1.0 / 1.5e-3})
    assert d["operating_point"]["gap"] == 1.1e-3
    assert d["zero_current"]["gain"] == 0.5e-3


def test_json_poles_are_re_im_pairs_and_infinities_are_null(design_json):
    poles = design_json["closed_loop"]["poles"]
    assert all(isinstance(p, list) and len(p) == 2 for p in poles)
    # Model (a) has an ideal derivative: unbounded noise gain and upper gain margin -> null.
    assert design_json["closed_loop_paper"]["noise_gain"] is None
    assert design_json["closed_loop_paper"]["gain_margin_upper_db"] is None
    lo, hi = design_json["closed_loop"]["kc_stability_interval"]
    assert lo < design_json["gap_loop"]["kc"] < hi


def test_json_closed_loop_limits(design_json):
    # kc_stability_limit is the held-timing lower limit of (a) (ERRATA 000-6) in every loop object.
    limit = design_json["closed_loop"]["kc_stability_limit"]
    assert 2 < limit < 2.2
    assert design_json["closed_loop_paper"]["kc_stability_interval"] == [limit, None]


def test_output_toml_is_written_atomically_and_reproducibly(tmp_path):
    first, second = tmp_path / "a.toml", tmp_path / "b.toml"
    for path in (first, second):
        result = run_cli("design", PAPER_CONFIG, "--output", path)
        assert result.returncode == 0, result.stderr
    assert first.read_bytes() == second.read_bytes()
    data = tomllib.loads(first.read_text())
    assert data["gap_loop"]["k_pid"] == pytest.approx(-11530, rel=0.01)
    assert not list(tmp_path.glob(".*.tmp"))


def test_tables_show_units_and_label_the_target_oscillator():
    result = run_cli("design", PAPER_CONFIG)
    assert result.returncode == 0
    text = result.stdout
    for expected in ("389 µH", "22.05 Hz", "-11.53 kA/m", "1.945 Ω", "365.6 µs", "NOT a closed-loop"):
        assert expected in text, expected
    assert "verdict (model (c), as run)" in text


def test_schema_is_json_schema_of_the_config():
    result = run_cli("schema")
    assert result.returncode == 0
    schema = json.loads(result.stdout)
    assert schema["$schema"].startswith("https://json-schema.org/")
    assert {"actuator", "drive", "current_loop", "gap_loop"} <= set(schema["properties"])
    inductance = schema["$defs"]["Coil"]["properties"]["inductance"]
    assert "string" in json.dumps(inductance)  # unit strings accepted


def test_init_writes_a_starter_that_designs_and_never_overwrites(tmp_path):
    path = tmp_path / "mine.toml"
    result = run_cli("init", path)
    assert result.returncode == 0
    assert result.stdout == "" and result.stderr == f"wrote {path}\n"  # stdout is for data, not messages
    assert "[actuator]" in path.read_text()
    assert run_cli("design", path).returncode == 0
    check = run_cli("check", path)  # a tuned design of the paper's actuator: the default requirements hold
    assert check.returncode == 0, check.stdout
    again = run_cli("init", path)
    assert again.returncode == 2 and "never overwrites" in again.stderr


def test_python_m_and_help():
    result = run_cli("--help")
    assert result.returncode == 0
    for command in ("design", "schema", "init"):
        assert command in result.stdout


@pytest.mark.parametrize("argv", [["--help"], ["design", str(PAPER_CONFIG)]])
def test_fast_commands_do_not_import_heavy_modules(argv):
    # DESIGN.md "Fast start": python-control, scipy.signal, scipy.optimize, matplotlib and pint
    # (no unit strings in this config) stay off the path of --help and design; so does
    # importlib.metadata (pydantic's plugin loader imports it, and plugins are off: plugins_off).
    probe = (
        "import sys, runpy; sys.argv = ['levtune'] + sys.argv[1:]\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "heavy = [m for m in ('control', 'scipy.signal', 'scipy.optimize', 'matplotlib', 'pint',"
        " 'importlib.metadata') if m in sys.modules]\n"
        "print('HEAVY', heavy, file=sys.stderr)"
    )
    if argv[0] == "design":  # levtune's consoles print no emoji codes: rich's table of them stays unread
        probe = probe.replace("'importlib.metadata')", "'importlib.metadata', 'rich._emoji_codes')")
    result = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True)
    assert "HEAVY []" in result.stderr, result.stderr[-500:]


def test_user_text_is_printed_as_given_not_as_emoji():
    # ':x:' is rich's emoji code for a cross mark; a value the user gave is echoed verbatim.
    result = run_cli("design", PAPER_CONFIG, "--step", "1 :x:")
    assert result.returncode == 2 and "'1 :x:'" in result.stderr, result.stderr


def test_design_of_the_paper_cascade_imports_only_its_parts():
    # Each part's design and analysis modules are imported where they are used: the paper
    # cascade (hybrid circuit, magnitude optimum, oscillator PID, no noise sigma) loads neither
    # the CDM designs and their results, nor the L(x) profiles, nor the noise analysis.
    unused = ("levtune.synthesis.cdm", "levtune.synthesis.observer", "levtune.synthesis.state_feedback",
              "levtune.pipeline.cdm_results", "levtune.plant.profile", "levtune.loop.noise")
    probe = (
        "import sys, runpy; sys.argv = ['levtune'] + sys.argv[1:]\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        f"print('LOADED', [m for m in {unused!r} if m in sys.modules], file=sys.stderr)"
    )
    result = subprocess.run([sys.executable, "-c", probe, "design", str(PAPER_CONFIG)], capture_output=True,
                            text=True)
    assert "LOADED []" in result.stderr, result.stderr[-500:]
    assert "Air-gap loop (oscillator PID)" in result.stdout


def test_config_models_are_built_when_a_config_is_first_validated():
    # Startup: the section models defer building their validators (the first config's are built
    # when it is validated, in the model of the sections it gives: config._validate; Config's own,
    # holding them all, only where a command needs it), and their field types are objects, not
    # postponed annotations that pydantic would evaluate as strings.
    probe = (
        "import sys, pydantic, levtune.config as c\n"
        "models = [m for m in vars(c).values() if isinstance(m, type) and issubclass(m, pydantic.BaseModel)]\n"
        "print('BUILT', sorted(m.__name__ for m in models if m.__pydantic_complete__))\n"
        "print('STRINGS', sorted(m.__name__ for m in models if any(isinstance(a, str) for a in "
        "m.__annotations__.values())))\n"
        "c.load_config(sys.argv[1])\n"
        "print('CONFIG', c.Config.__pydantic_complete__, [m.__pydantic_complete__ for m, _ in "
        "c._SECTIONS_MODELS.values()])"
    )
    result = subprocess.run([sys.executable, "-c", probe, str(PAPER_CONFIG)], capture_output=True, text=True)
    # Environment is built at import: the Config's default environment is an instance of it
    assert "BUILT ['Environment']\nSTRINGS []\nCONFIG False [True]" in result.stdout, result.stdout + result.stderr[-500:]


@pytest.mark.parametrize("user", [None, "logfire"])
def test_console_script_turns_pydantic_plugins_off_unless_the_user_says(user):
    # main() spares every run pydantic's scan of all installed distributions for plugins (as
    # typer does for its own validators); a PYDANTIC_DISABLE_PLUGINS the user set is kept.
    probe = (
        "import os, sys, runpy; sys.argv = ['levtune', '--help']\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "print('PLUGINS', os.environ.get('PYDANTIC_DISABLE_PLUGINS'), file=sys.stderr)"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
    if user is not None:
        env["PYDANTIC_DISABLE_PLUGINS"] = user
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert f"PLUGINS {user or '__all__'}" in result.stderr, result.stderr[-500:]


@pytest.mark.parametrize("args", [("design", "missing.toml"), ("design", str(PAPER_CONFIG), "--json"),
                                  ("sweep-kc", str(PAPER_CONFIG), "--kc", "3,x")])
def test_in_process_runner_is_the_console_script(args):
    # The tests call the CLI in-process (conftest.run_cli); the console script gives the same.
    ours, theirs = run_cli(*args), run_cli_subprocess(*args)
    assert (ours.returncode, ours.stdout, ours.stderr) == (theirs.returncode, theirs.stdout, theirs.stderr)


@pytest.mark.parametrize("given, metres", [("0.1 mm", 1e-4), ("-50 um", -5e-5), ("2e-4", 2e-4), (None, 1e-4)])
def test_design_step_takes_units_as_simulate_step_does(tmp_path, monkeypatch, given, metres):
    from levtune.report import plots

    steps = []
    monkeypatch.setattr(plots, "design_plots", lambda design, path, step: steps.append(step))
    args = ["--step", given] if given is not None else []
    result = run_cli("design", PAPER_CONFIG, "--json", "--plot", tmp_path / "d.png", *args)
    assert result.returncode == 0, result.stderr
    assert steps == [metres]


@pytest.mark.parametrize("bad", ["0.1 kg", "abc", "1,5 mm", "true"])
def test_design_and_simulate_refuse_a_bad_step_alike(tmp_path, bad):
    design = run_cli("design", PAPER_CONFIG, "--plot", tmp_path / "d.png", "--step", bad)
    simulate = run_cli("simulate", PAPER_CONFIG, "--step", bad, "--json")
    assert design.returncode == simulate.returncode == 2
    assert design.stdout == "" and "Traceback" not in design.stderr
    assert design.stderr.startswith("error: --step: ")
    # one parser: the same reason after the option name (simulate names the scenario key too)
    assert design.stderr.removeprefix("error: --step: ") == simulate.stderr.removeprefix("error: --step: step: ")
    assert not list(tmp_path.iterdir())
