"""levtune export-header: the C header, its vendor formats, and the command's contract."""

from __future__ import annotations

import functools
import hashlib
import itertools
import re
import shutil
import subprocess

import numpy as np
import pytest
import slow
from conftest import CONFIGS, PAPER_CONFIG, config_variant, paper_config_data, run_cli
from numeric import assert_same_roots

from levtune.config import load_config
from levtune.errors import ConfigError
from levtune.firmware import controllers, header, targets, vendor
from levtune.pipeline.run import design

BUNDLED = sorted(CONFIGS.glob("*.toml"))
TARGETS = ("generic", "stm32", "c2000")
FORMATS = (None, "q15", "q31")
HOST_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
ARM_FLAGS = ("-std=c99", "-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard",
             "-Wall", "-Wextra", "-Werror", "-pedantic")


@functools.cache
def bundled_design(path):
    """The design export-header uses (header.design_for_export: no idealised models, so the
    warnings, and with them the header's bytes, depend on the config alone)."""
    return header.design_for_export(load_config(path))


def render(path, **settings) -> str:
    d = bundled_design(path)
    return header.render(d, config_name=path.name, settings=header.Settings(**settings)).text


def write_toml(tmp_path, data, name="actuator.toml"):
    import tomli_w

    path = tmp_path / name
    path.write_text(tomli_w.dumps(data))
    return path


# ---------------------------------------------------------------------------------------------
# Compiles warning-free, everywhere


MOCK_VENDOR = """
typedef float float32_t;
typedef struct {
    float32_t A0, A1, A2;
    float32_t state[3];
    float32_t Kp, Ki, Kd;
} arm_pid_instance_f32;                   /* CMSIS-DSP arm_math.h layout */
typedef struct dcl_css DCL_CSS;
typedef struct dcl_pi_sps { float32_t Kp, Ki, Umax, Umin, Imax, Imin; } DCL_PI_SPS;
typedef struct dcl_pi {
    float32_t Kp, Ki, i10, Umax, Umin, i6, i11, Imax, Imin;
    DCL_PI_SPS *sps;
    DCL_CSS *css;
} DCL_PI;                                 /* DCL v3.4 DCLF32.h layout */
typedef struct dcl_pid_sps { float32_t Kp, Ki, Kd, Kr, c1, c2, Umax, Umin; } DCL_PID_SPS;
typedef struct dcl_pid {
    float32_t Kp, Ki, Kd, Kr, c1, c2, d2, d3, i10, i14, Umax, Umin;
    DCL_PID_SPS *sps;
    DCL_CSS *css;
} DCL_PID;
"""


def use_everything(text: str, d, fixed) -> str:
    """A translation unit that calls every function and expands every initialiser."""
    ftype = "float" if fixed is None else ("int16_t" if fixed == "q15" else "int32_t")
    zero = "0.0f" if fixed is None else "0"
    lines = ["#include <stdint.h>", MOCK_VENDOR, '#include "controller.h"', "int use(void);",
             "int use(void)", "{", "    volatile float sink = 0.0f;", "    volatile int32_t isink = 0;"]
    for name, b in controllers.blocks(d).items():
        args = ", ".join([zero] * len(b.args))
        lines += [f"    {{\n        levtune_{name}_state s;\n        levtune_{name}_init(&s);"]
        if len(b.outputs) == 1:
            lines.append(f"        isink = (int32_t)levtune_{name}_step(&s, {args});")
        else:
            lines.append(f"        {ftype} out[{len(b.outputs)}];\n        levtune_{name}_step(&s, {args}, out);"
                         f"\n        isink = (int32_t)out[0];")
        lines.append("    }")
    lines.append(f"    isink = (int32_t)levtune_duty_from_voltage({zero});")
    for sensor in ("gap", "current"):
        if f"levtune_{sensor}_from_counts" in text:
            lines.append(f"    isink = (int32_t)levtune_{sensor}_from_counts(100u);")
    if "levtune_ccr_from_duty" in text:
        lines.append("    isink = (int32_t)levtune_ccr_from_duty(0.5f);")
    if "LEVTUNE_ARM_PID_INIT" in text:
        lines.append("    {\n        arm_pid_instance_f32 pid = LEVTUNE_ARM_PID_INIT;\n        sink = pid.A0 + pid.Kd;\n    }")
    for tag, kind in (("CURRENT", "DCL_PI"), ("GAP", "DCL_PID")):
        if f"LEVTUNE_DCL_{tag}_INIT" in text:
            lines.append(f"    {{\n        {kind} c = LEVTUNE_DCL_{tag}_INIT;\n        {kind}_SPS sps = "
                         f"LEVTUNE_DCL_{tag}_SPS_INIT;\n        sink = c.Kp + sps.Ki;\n    }}")
    lines += ["    return (int)isink + (int)sink;", "}", ""]
    return "\n".join(lines)


def compile_only(compiler, flags, text, d, fixed, tmp_path):
    (tmp_path / "controller.h").write_text(text)
    (tmp_path / "use.c").write_text(use_everything(text, d, fixed))
    result = subprocess.run([compiler, *flags, "-O2", "-c", str(tmp_path / "use.c"), "-o", str(tmp_path / "use.o")],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def _header_case_id(case) -> str:
    path, target, fixed = case
    return f"{path.stem}-{target}-{fixed or 'float32'}"


HEADER_CASES = list(itertools.product(BUNDLED, TARGETS, FORMATS))
LATIN_CASES = [(path, target, FORMATS[(c + t) % 3]) for c, path in enumerate(BUNDLED) for t, target in enumerate(TARGETS)]
"""The default run's 18 of the 54 headers per compiler: every config with every target, and
with every format; every target with every format (the format shifts with config and target)."""


@pytest.mark.parametrize("case", slow.split(HEADER_CASES, LATIN_CASES, ids=_header_case_id))
@pytest.mark.parametrize("compiler", ["gcc", "arm-none-eabi-gcc"])
def test_header_compiles_warning_free(compiler, case, tmp_path):
    path, target, fixed = case
    if shutil.which(compiler) is None:
        pytest.skip(reason=f"{compiler!r} not found (Debian: {'gcc' if compiler == 'gcc' else 'gcc-arm-none-eabi'})")
    text = render(path, target=target, fixed=fixed)
    compile_only(compiler, HOST_FLAGS if compiler == "gcc" else ARM_FLAGS, text, bundled_design(path), fixed, tmp_path)


# ---------------------------------------------------------------------------------------------
# Content


def test_header_layout_and_provenance():
    text = render(PAPER_CONFIG)
    digest = header.config_sha256(load_config(PAPER_CONFIG))
    assert f"sha256     {digest} (of the config's values)" in text
    assert digest != hashlib.sha256(PAPER_CONFIG.read_bytes()).hexdigest()  # not the file's bytes
    assert "config     rickwaertz2021.toml" in text and "actuator   rwth-hybrid-actuator" in text
    assert "levtune 0.1.0" in text
    assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), "no timestamps"
    assert "-std=c99" in text and "fusing multiply-adds" in text  # why float32 agreement needs no FMA
    for name in ("levtune_current_init", "levtune_current_step", "levtune_gap_init", "levtune_gap_step",
                 "levtune_zero_current_step", "levtune_duty_from_voltage"):
        assert "static inline" in text and f"{name}(" in text
    assert "#define LEVTUNE_GAP_K_PID (-11532.583f)" in text
    assert "A/m, K_PID (negative)" in text
    # every float literal has the f suffix (a double constant would promote the arithmetic)
    code = re.sub(r"/\*.*?\*/", "", text.split("#ifndef")[1], flags=re.S)
    for literal in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)(?![\w.])", code):
        pytest.fail(f"float literal without f suffix: {literal}")
    # the coefficients are the float32 roundings of the analysed matrices
    gap = controllers.blocks(bundled_design(PAPER_CONFIG))["gap"]
    assert f"#define LEVTUNE_GAP_C_0_0 {header.c_float(gap.C[0, 0])}" in text


def test_same_config_gives_the_same_bytes(tmp_path):
    out = tmp_path / "paper.h"
    first = run_cli("export-header", PAPER_CONFIG, "-o", out)
    assert first.returncode == 0, first.stderr
    assert "wrote" in first.stderr
    content, mtime = out.read_bytes(), out.stat().st_mtime_ns
    second = run_cli("export-header", PAPER_CONFIG, "-o", out)
    assert second.returncode == 0 and "unchanged" in second.stderr
    assert out.read_bytes() == content
    assert out.stat().st_mtime_ns == mtime, "an identical header is not rewritten"
    assert content.decode() == render(PAPER_CONFIG)
    assert not list(tmp_path.glob(".*.tmp")), "no temporary file left behind"
    stdout = run_cli("export-header", PAPER_CONFIG, "-o", "-")
    assert stdout.stdout == content.decode()


def test_render_header_is_what_the_command_writes(tmp_path):
    # levtune check --headers compares with header.render_header
    out = tmp_path / "x.h"
    assert run_cli("export-header", PAPER_CONFIG, "-o", out).returncode == 0
    assert header.render_header(load_config(PAPER_CONFIG), PAPER_CONFIG) == out.read_text()
    assert header.header_filename(load_config(PAPER_CONFIG), PAPER_CONFIG) == "rickwaertz2021.h"


def test_hostile_names_stay_in_the_comment(tmp_path):
    data = paper_config_data()
    data["actuator"]["name"] = 'x */ #include <evil.h>\n#define X0 ??/\n"quoted" café'
    cfg_path = write_toml(tmp_path, data, "evil *x?? name.toml")
    out = tmp_path / "evil.h"
    result = run_cli("export-header", cfg_path, "-o", out)
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert text.isascii()
    assert "evil.h" in text  # the name is still there to read ...
    directives = [line for line in text.splitlines() if line.lstrip().startswith("#")]
    assert all(re.match(r"#(ifndef|define|endif)\b|#include <stdint.h>$", line) for line in directives), directives
    assert "??" not in text and "*/ #include" not in text
    if shutil.which("gcc"):
        (tmp_path / "t.c").write_text('#include "evil.h"\n')
        pre = subprocess.run(["gcc", "-std=c99", "-E", "-I", str(tmp_path), str(tmp_path / "t.c")],
                             capture_output=True, text=True)
        assert pre.returncode == 0 and "evil" not in pre.stdout.split("t.c")[-1]


def test_identifier_and_comment_helpers():
    assert header.comment_text("a */ b /* c ?? d \\ e\nf") == "a __ b __ c __ d _ e_f"
    assert header.c_identifier("9 lives-cfg") == "C_9_lives_cfg"
    assert header.check_prefix("maglev1_") == "maglev1_"
    for bad in ("1x", "", "a-b", "x" * 25, "a b", "_x"):
        with pytest.raises(ConfigError, match="prefix"):
            header.check_prefix(bad)


def test_custom_prefix(tmp_path):
    out = tmp_path / "m.h"
    assert run_cli("export-header", PAPER_CONFIG, "--prefix", "maglev1_", "-o", out).returncode == 0
    text = out.read_text()
    assert "static inline float maglev1_gap_step(maglev1_gap_state *s" in text
    assert "#define MAGLEV1_X0 " in text and "levtune_" not in text.split("#ifndef")[1]
    assert "#ifndef MAGLEV1_RICKWAERTZ2021_H" in text


@pytest.mark.parametrize("args, message", [
    (("--target", "avr"), "unknown target 'avr'"),
    (("--prefix", "1bad"), "prefix '1bad'"),
    (("--fixed", "q7"), "unknown fixed-point format 'q7'"),
    (("--timer-clock", "fast"), "--timer-clock"),
    (("--timer-clock", "-5"), "positive frequency"),
])
def test_bad_options_exit_2_without_output(tmp_path, args, message):
    out = tmp_path / "x.h"
    result = run_cli("export-header", PAPER_CONFIG, *args, "-o", out)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) <= 2
    assert not out.exists()


def test_missing_config_exits_2(tmp_path):
    result = run_cli("export-header", tmp_path / "nope.toml", "-o", tmp_path / "x.h")
    assert result.returncode == 2 and "no such file" in result.stderr
    assert not (tmp_path / "x.h").exists()


def test_unstable_loop_is_refused_unless_forced(tmp_path):
    data = paper_config_data()
    data["gap_loop"]["kc"] = 2.05  # as-run unstable (stable for 2.3 < kc < 8.5)
    cfg_path = write_toml(tmp_path, data)
    out = tmp_path / "u.h"
    result = run_cli("export-header", cfg_path, "-o", out)
    assert result.returncode == 2
    assert "unstable" in result.stderr and "--force" in result.stderr and "gap_loop.kc" in result.stderr
    assert not out.exists()
    forced = run_cli("export-header", cfg_path, "-o", out, "--force")
    assert forced.returncode == 0, forced.stderr
    text = out.read_text()
    assert "FORCED EXPORT" in text and "UNSTABLE" in text
    assert "FORCED EXPORT" in forced.stderr


def test_unstable_thesis_design_is_refused_unless_forced(tmp_path):
    # The CDM current PI with tau_c = 5 ms at 2 ms is unstable as run (tau_c >= 4.5 T = 9.1 ms):
    # the thesis pipeline refuses it, and --force exports it with the refusal in the header.
    import tomllib

    data = tomllib.loads((CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8"))
    data["current_loop"]["tau"] = 5e-3
    data.pop("requirements", None)
    cfg_path = write_toml(tmp_path, data)
    out = tmp_path / "u.h"
    result = run_cli("export-header", cfg_path, "-o", out)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "unstable as run" in result.stderr and "current_loop.tau" in result.stderr
    assert "--force writes it anyway" in result.stderr and "paper cascade only" not in result.stderr
    assert not out.exists()
    forced = run_cli("export-header", cfg_path, "-o", out, "--force")
    assert forced.returncode == 0, forced.stderr
    text = out.read_text()
    assert "FORCED EXPORT" in text and "UNSTABLE as run: the discrete current loop, CDM PI" in text
    assert "Current loop alone: UNSTABLE" in text
    assert "FORCED EXPORT" in forced.stderr


def weak_paper() -> str:
    """The paper config at K_c 9.3 with the computed current gains (no applied_kp / applied_tn):
    stable as run, but PM 4.2 deg and an upper gain margin of 0.69 dB against the config's
    requirements of 20 deg and 6 dB."""
    text = PAPER_CONFIG.read_text(encoding="utf-8").replace("kc = 3.5 ", "kc = 9.3 ")
    return "\n".join(row for row in text.splitlines() if not row.startswith("applied_")) + "\n"


def test_a_design_that_fails_its_requirements_is_refused_unless_forced(tmp_path):
    from levtune.commands import check

    cfg_path = tmp_path / "weak.toml"
    cfg_path.write_text(weak_paper(), encoding="utf-8")
    assert design(load_config(cfg_path)).closed_loop.stable
    include = tmp_path / "include"
    include.mkdir()
    out = include / "weak.h"
    refused = run_cli("export-header", cfg_path, "-o", out)
    assert refused.returncode == 2 and not out.exists() and "Traceback" not in refused.stderr
    (line,) = refused.stderr.strip().splitlines()
    assert line.startswith(f"error: {cfg_path}: requirements.min_phase_margin: the design fails ")
    assert "requirements.min_phase_margin: phase margin 4.2° as run (loop cut at i_ref), required ≥ 20°" in line
    assert "requirements.min_gain_margin_upper: upper gain margin 0.69 dB" in line and "--force" in line

    forced = run_cli("export-header", cfg_path, "-o", out, "--force")
    assert forced.returncode == 0, forced.stderr
    text = out.read_text()
    assert " * options    --target generic --prefix levtune_ --force\n" in text
    assert "- FORCED EXPORT: fails requirements.min_phase_margin: phase margin 4.2 deg as run (loop cut at i_ref), required >= 20 deg" in text
    assert "- FORCED EXPORT: fails requirements.min_gain_margin_upper: upper gain margin 0.69 dB" in text
    assert "warning: FORCED EXPORT: fails requirements.min_phase_margin" in forced.stderr

    # check --headers: the forced header is what export-header --force writes (it records --force),
    # and the requirements still fail
    report = check.check_file(str(cfg_path), include)
    by_key = {r.key: r for r in report.results}
    assert by_key["header"].passed and not by_key["requirements.min_phase_margin"].passed
    assert check.exit_code([report]) == 1

    # A header exported while the config still passed is no longer what export-header writes.
    passing = run_cli("export-header", PAPER_CONFIG, "-o", out)
    assert passing.returncode == 0 and "--force" not in out.read_text().split(" * options")[1].splitlines()[0]
    (stale,) = [r for r in check.check_file(str(cfg_path), include).results if r.key == "header"]
    assert stale.status == "fail" and "refuses this config, which fails requirements.min_phase_margin" in stale.message
    assert "export with --force" in stale.message


def test_force_on_a_passing_design_changes_nothing(tmp_path):
    plain, forced = tmp_path / "a.h", tmp_path / "b.h"
    assert run_cli("export-header", PAPER_CONFIG, "-o", plain).returncode == 0
    assert run_cli("export-header", PAPER_CONFIG, "-o", forced, "--force").returncode == 0
    assert plain.read_bytes() == forced.read_bytes() and b"FORCED" not in plain.read_bytes()


@pytest.mark.parametrize("name, section, key", [
    ("ahmed2016-state-feedback", "gap_loop", "gap_loop.tau"),
    ("ahmed2016-zero-power", "zero_power", "zero_power.tau"),
    ("ahmed2016-observer-dob", "gap_loop", None),
])
def test_force_exports_every_thesis_kind_unstable_as_run(name, section, key):
    # The outer loop itself unstable as run (tau far below the stable range at 2 ms): refused,
    # and with force the header carries the refusal and the FORCED EXPORT warning.
    from levtune.errors import UnstableDesignError

    path = CONFIGS / f"{name}.toml"
    cfg = load_config(path)
    cfg = cfg.model_copy(update={section: getattr(cfg, section).model_copy(update={"tau": 0.004})})
    with pytest.raises(UnstableDesignError) as refused:
        design(cfg, reference_models=False)
    assert key is None or refused.value.key == key
    with pytest.raises(ConfigError, match="--force writes it anyway"):
        header.design_for_export(cfg)
    d = header.design_for_export(cfg, force=True)
    assert not d.closed_loop.stable
    assert f"UNSTABLE as run: {refused.value.message}" in d.warnings
    text = header.render(d, config_name=path.name, settings=header.Settings(force=True)).text
    assert "FORCED EXPORT" in text and "UNSTABLE as run" in text


def test_export_section_sets_defaults_and_options_override(tmp_path):
    data = paper_config_data()
    data["export"] = {"target": "stm32", "prefix": "ml_", "file": "out/ml.h", "timer_clock": "180 MHz"}
    (tmp_path / "out").mkdir()
    cfg_path = write_toml(tmp_path, data)
    result = run_cli("export-header", cfg_path)
    assert result.returncode == 0, result.stderr
    text = (tmp_path / "out" / "ml.h").read_text()
    assert "ml_gap_step" in text and "#define ML_TIMER_ARR 9000u" in text
    assert header.header_filename(load_config(cfg_path), cfg_path) == "out/ml.h"
    other = tmp_path / "g.h"
    result = run_cli("export-header", cfg_path, "--target", "generic", "--prefix", "lt_", "-o", other)
    assert result.returncode == 0
    text = other.read_text()
    assert "lt_gap_step" in text and "TIMER_ARR" not in text
    data["export"]["prefix"] = "9x"
    bad = write_toml(tmp_path, data, "bad.toml")
    result = run_cli("export-header", bad)
    assert result.returncode == 2 and "export.prefix" in result.stderr


# ---------------------------------------------------------------------------------------------
# STM32: timer and CMSIS-DSP arm_pid


def test_timer_arr():
    assert vendor.timer_arr(216e6, 10e3) == (10800, 10e3)
    text = render(PAPER_CONFIG, target="stm32")
    assert "#define LEVTUNE_TIMER_ARR 10800u" in text
    assert "#define LEVTUNE_TIMER_CLOCK_HZ 216000000u" in text


def test_arm_pid_coefficients(paper_design):
    a = vendor.arm_pid(paper_design)
    g = paper_design.gains
    kp, ki, kd, ts = g.k_pid, g.k_pid / g.tn, g.k_pid * g.tv, g.gap_dt
    assert a.a0 == pytest.approx(kp + ki * ts + kd / ts)
    assert a.a1 == pytest.approx(-kp - 2 * kd / ts)
    assert a.a2 == pytest.approx(kd / ts)
    # CMSIS arm_pid_init_f32 computes A0 = Kp + Ki + Kd from the instance fields: per sample
    assert a.kp + a.instance_ki + a.instance_kd == pytest.approx(a.a0)
    text = render(PAPER_CONFIG, target="stm32")
    assert f"#define LEVTUNE_ARM_PID_A0 {header.c_float(a.a0)}" in text
    assert "DIFFERENT controller" in text and "no derivative filter, no anti-windup" in text
    assert "levtune analysed this variant as run in place of the PID: stable" in text


def test_arm_pid_block_is_the_incremental_pid(paper_design):
    from levtune.loop.lti import frequency_response

    a = vendor.arm_pid(paper_design)
    w = np.geomspace(1, 3000, 40)
    z = np.exp(1j * w * a.ts)
    expected = (a.a0 + a.a1 / z + a.a2 / z**2) / (1 - 1 / z)
    np.testing.assert_allclose(frequency_response(a.block, w, input=0), expected, rtol=1e-9)
    np.testing.assert_allclose(frequency_response(a.block, w, input=1), -expected, rtol=1e-9)


def test_arm_pid_variant_analysis_against_python_control():
    # Independent closed loop: python-control transfer functions of the lifted inner loop (from
    # i_cmd to gap), one gap sample of delay and arm_pid's C(z); negative feedback.
    control = pytest.importorskip("control")
    from levtune.loop import cascade
    from levtune.loop.lti import lift

    d = design(config_variant(zero_current=None))
    a = vendor.arm_pid(d)
    g = d.gains
    inner = lift(cascade.inner_loop_discrete(g), round(g.gap_dt / g.current_dt))
    plant = control.ss(inner.A, inner.B, inner.C[:1], inner.D[:1], inner.dt)
    pid = control.tf([a.a0, a.a1, a.a2], [1.0, -1.0, 0.0], inner.dt)
    delay = control.tf([1.0], [1.0, 0.0], inner.dt)
    closed = control.feedback(pid * delay * plant, 1)
    theirs = np.asarray(closed.poles())
    theirs = theirs[np.abs(theirs) > 1e-9]
    ours = a.analysis.poles_z[np.abs(a.analysis.poles_z) > 1e-9]
    assert_same_roots(ours, theirs, rtol=1e-6, atol=1e-8)
    assert a.analysis.stable == bool(np.all(np.abs(theirs) < 1))


def test_arm_pid_left_out_when_unstable(monkeypatch, paper_design):
    real = vendor.arm_pid

    def unstable(d):
        from dataclasses import replace

        result = real(d)
        return replace(result, analysis=replace(result.analysis, stable=False))

    monkeypatch.setattr(vendor, "arm_pid", unstable)
    h = header.render(paper_design, config_name="p.toml", settings=header.Settings(target="stm32"))
    assert "NOT EMITTED" in h.text and "ARM_PID_A0" not in h.text
    assert any("arm_pid" in w for w in h.warnings)


# ---------------------------------------------------------------------------------------------
# C2000: DCL


def _dcl_pi_c3(f, rk, yk):
    i10, out = 0.0, []
    for r, y in zip(rk, yk):
        v1 = r - y
        i10 = v1 * f["Ki"] + i10
        out.append(f["Kp"] * v1 + i10)
    return np.array(out)


def _dcl_pid(f, rk, yk, parallel):
    """DCL_runPID_C2 (ideal, derivative on yk, Kr) or _C3 (parallel, derivative on the error),
    linear range (no clamp), float64."""
    d2 = d3 = i10 = 0.0
    out = []
    for r, y in zip(rk, yk):
        e = r - y
        if parallel:
            i10 = e * f["Ki"] + i10
            v1 = e * f["Kd"] * f["c1"]
        else:
            i10 = e * f["Ki"] * f["Kp"] + i10
            v1 = y * f["Kd"] * f["c1"]
        v4 = v1 - d2 - d3
        d2, d3 = v1, v4 * f["c2"]
        out.append(f["Kp"] * e + i10 + v4 if parallel else (f["Kr"] * r - y - v4) * f["Kp"] + i10)
    return np.array(out)


def _block64(b, columns):
    x = np.zeros(b.n_states)
    out = []
    for s in np.column_stack(columns):
        out.append((b.C @ x + b.D @ s)[0])
        x = b.A @ x + b.B @ s
    return np.array(out)


DCL_CASES = {
    "paper": {}, "error-derivative": {"gap_loop.derivative_on": "error", "gap_loop.kc": 4.0},
    "backward-euler": {"gap_loop.discretization": "backward-euler", "current_loop.discretization": "zoh"},
}


@pytest.mark.parametrize("name", [*DCL_CASES, "ahmed2016-pd"])
def test_dcl_values_are_the_analysed_controller(name):
    d = (bundled_design(CONFIGS / "ahmed2016-pd.toml") if name == "ahmed2016-pd"
         else design(config_variant(**DCL_CASES[name])))
    blocks = controllers.blocks(d)
    rng = np.random.default_rng(2)
    x0 = d.operating_point.gap
    ref, meas = x0 + rng.normal(0, 1e-5, 300), x0 + rng.normal(0, 1e-5, 300)
    gap = blocks["gap"]
    dcl = vendor.dcl_pid(gap)
    assert not dcl.reason, dcl.reason
    assert all(dcl.fields[k] >= 0 for k in ("Kp", "Ki", "Kd", "Kr")), "DCL rejects negative gains"
    columns = [ref - meas, meas - x0][:len(gap.signals)]
    ours = _block64(gap, columns)
    theirs = _dcl_pid(dcl.fields, x0 - ref, x0 - meas, parallel=dcl.run == "DCL_runPID_C3")
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-9 * np.max(np.abs(ours)))
    pi = vendor.dcl_pi(blocks["current"])
    assert not pi.reason and pi.fields["Kp"] > 0 and pi.fields["Ki"] > 0
    i_ref, i_meas = rng.normal(0, 1, 300), rng.normal(0, 1, 300)
    ours = _block64(blocks["current"], [i_ref - i_meas])
    np.testing.assert_allclose(_dcl_pi_c3(pi.fields, i_ref, i_meas), ours, rtol=0, atol=1e-9 * np.max(np.abs(ours)))


def test_c2000_header_names_the_dcl_functions():
    text = render(PAPER_CONFIG, target="c2000")
    assert "DCL v3.4" in text and "DCL_runPI_C3" in text and "DCL_runPID_C2" in text
    assert "SIGN NORMALISATION" in text and "LEVTUNE_X0 - gap_ref" in text
    assert ".Imax = LEVTUNE_DCL_CURRENT_IMAX" in text and ".Imax" not in text.split("DCL_PID for")[1]
    gap_fields = re.findall(r"#define LEVTUNE_DCL_GAP_(KP|KI|KD|KR) ([^ ]+)", text)
    assert gap_fields and all(not v.startswith("(-") for _, v in gap_fields), "positive gains"


# ---------------------------------------------------------------------------------------------
# Fixed point and sensors


@pytest.mark.parametrize("fmt", ["q15", "q31"])
def test_fixed_point_header_states_scaling_and_rounding(fmt):
    text = render(PAPER_CONFIG, fixed=fmt)
    assert f"FIXED POINT {fmt}" in text
    assert "1 LSB = " in text and "Worst-case rounding per step" in text
    assert "Coefficient rounding: at most" in text
    assert "Gap loop with the quantised gap PID, as run: stable" in text
    ctype = "int16_t" if fmt == "q15" else "int32_t"
    assert f"static inline {ctype} levtune_gap_step(levtune_gap_state *s, {ctype} gap_ref, {ctype} gap_meas)" in text
    code = [line for line in text.splitlines() if not line.lstrip().startswith(("*", "/*", "#define"))]
    assert not any("float" in line for line in code), "no float arithmetic on an FPU-less part"


def test_sensors_section_converts_counts(tmp_path):
    data = paper_config_data()
    data["sensors"] = {"adc_bits": 12, "adc_reference": "3.3 V",
                       "gap": {"gain": "2 V/mm", "offset": "0.3 V"},
                       "current": {"sensitivity": "0.206 V/A", "offset": "1.65 V"}}
    cfg_path = write_toml(tmp_path, data)
    d = design(load_config(cfg_path))
    scales = targets.sensor_scales(d.config.sensors)
    lsb = 3.3 / 4096
    counts = 2000
    assert counts * scales["gap"][0] + scales["gap"][1] == pytest.approx((counts * lsb - 0.3) / 2000.0)
    assert counts * scales["current"][0] + scales["current"][1] == pytest.approx((counts * lsb - 1.65) / 0.206)
    text = header.render(d, config_name="a.toml", settings=header.Settings()).text
    assert "levtune_gap_from_counts(uint32_t counts)" in text and "levtune_current_from_counts" in text
    if shutil.which("gcc"):
        (tmp_path / "controller.h").write_text(text)
        (tmp_path / "m.c").write_text('#include <stdio.h>\n#include "controller.h"\nint main(void)\n{\n'
                                      '    printf("%.9g %.9g\\n", (double)levtune_gap_from_counts(2000u), '
                                      "(double)levtune_current_from_counts(2000u));\n    return 0;\n}\n")
        subprocess.run(["gcc", *HOST_FLAGS, "-o", str(tmp_path / "m"), str(tmp_path / "m.c")], check=True)
        gap, cur = map(float, subprocess.run([str(tmp_path / "m")], capture_output=True, text=True).stdout.split())
        assert gap == pytest.approx((counts * lsb - 0.3) / 2000.0, rel=1e-6)
        assert cur == pytest.approx((counts * lsb - 1.65) / 0.206, rel=1e-6)


@pytest.mark.parametrize("sensors, message", [
    ({"adc_bits": 12, "gap": {"gain": "2 V/mm"}}, "adc_reference"),
    ({"adc_bits": 12, "adc_reference": 3.3, "gap": {"gain": "2 V/mm", "counts_per_metre": 1e6}}, "at most one"),
    ({"gap": {"counts_per_metre": 1e6}}, "sensors.adc_bits: a sensor given with its ADC scaling needs adc_bits"),
    ({"adc_bits": 12, "current": {"offset_counts": 2048, "noise": "10 mA"}},
     "sensors.current.offset_counts: an offset belongs to the ADC scaling"),
    ({"adc_bits": 40, "adc_reference": 3.3, "gap": {"gain": 2000}}, "sensors.adc_bits"),
    ({"adc_bits": 12, "adc_reference": 3.3}, "sensors.gap"),
])
def test_bad_sensor_sections(tmp_path, sensors, message):
    data = paper_config_data()
    data["sensors"] = sensors
    result = run_cli("export-header", write_toml(tmp_path, data), "-o", tmp_path / "x.h")
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert not (tmp_path / "x.h").exists()


def test_thesis_loops_trace(tmp_path):
    cfg = CONFIGS / "ahmed2016-observer-dob.toml"
    csv_in = tmp_path / "in.csv"
    csv_in.write_text("i_meas,gap_meas\n4.4,0.008\n4.5,0.0081\n")
    result = run_cli("trace", cfg, "--loop", "observer", "--input", csv_in)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0] == "i_meas,gap_meas,gap_est,vel_est"
    csv_in.write_text("i_ref,i_applied,gap_meas\n4.4,4.4,0.008\n")
    assert run_cli("trace", cfg, "--loop", "dob", "--input", csv_in).returncode == 0
    sf = CONFIGS / "ahmed2016-state-feedback.toml"
    csv_in.write_text("gap_ref,gap_meas,i_meas\n0.008,0.008,4.7\n")
    result = run_cli("trace", sf, "--loop", "state-feedback", "--input", csv_in)
    assert result.returncode == 0 and result.stdout.splitlines()[0] == "gap_ref,gap_meas,i_meas,v"


def test_fast_commands_import_no_heavy_modules(tmp_path):
    # DESIGN.md "Fast start": export-header and trace stay off python-control, scipy.signal,
    # scipy.optimize and matplotlib.
    import sys

    csv_in = tmp_path / "in.csv"
    csv_in.write_text("i_ref,i_meas\n1.0,0.5\n")
    for argv in (["export-header", str(PAPER_CONFIG), "--target", "stm32", "-o", str(tmp_path / "a.h")],
                 ["export-header", str(CONFIGS / "ahmed2016-observer-dob.toml"), "--fixed", "q15", "-o",
                  str(tmp_path / "b.h")],
                 ["trace", str(PAPER_CONFIG), "--loop", "current", "--input", str(csv_in)]):
        code = ("import sys\nfrom levtune.cli import app\nsys.argv = ['levtune'] + " + repr(argv) + "\n"
                "try:\n    app()\nexcept SystemExit:\n    pass\n"
                "heavy = [m for m in ('control', 'scipy.signal', 'scipy.optimize', 'matplotlib') if m in sys.modules]\n"
                "print(heavy)\n")
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert result.stdout.strip().splitlines()[-1] == "[]", (argv, result.stdout, result.stderr)


@pytest.mark.parametrize("fmt", ["q15", "q31"])
def test_fixed_point_duty_and_sensor_conversions_equal_the_integer_reference(tmp_path, fmt):
    # The q15/q31 duty_from_voltage and *_from_counts in C against fixedpoint.duty_q / sensor_q
    # (the Python integer references), bit for bit, over the whole input range.
    if shutil.which("gcc") is None:
        pytest.skip(reason="'gcc' not found (Debian: gcc)")
    from levtune.firmware import fixedpoint

    data = paper_config_data()
    data["sensors"] = {"adc_bits": 12, "adc_reference": "3.3 V",
                       "gap": {"gain": "2 V/mm", "offset": "0.3 V"},
                       "current": {"sensitivity": "0.206 V/A", "offset": "1.65 V"}}
    d = design(load_config(write_toml(tmp_path, data)))
    text = header.render(d, config_name="a.toml", settings=header.Settings(fixed=fmt)).text
    quantised = fixedpoint.quantise(d, fmt)
    terms = fixedpoint.sensor_terms(targets.sensor_scales(d.config.sensors), fmt, d)
    top = (1 << (fixedpoint.FORMATS[fmt][0] - 1)) - 1
    voltages = np.unique(np.linspace(-top - 1, top, 257).astype(np.int64))
    counts = np.arange(0, 4096, 15)
    ctype = "int16_t" if fmt == "q15" else "int32_t"
    (tmp_path / "controller.h").write_text(text)
    (tmp_path / "m.c").write_text(
        '#include <stdio.h>\n#include "controller.h"\nint main(void)\n{\n'
        + "".join(f"    printf(\"%ld\\n\", (long)levtune_duty_from_voltage(({ctype}){v}L));\n" for v in voltages)
        + "".join(f"    printf(\"%ld %ld\\n\", (long)levtune_gap_from_counts({c}u), "
                  f"(long)levtune_current_from_counts({c}u));\n" for c in counts)
        + "    return 0;\n}\n")
    subprocess.run(["gcc", *HOST_FLAGS, "-o", str(tmp_path / "m"), str(tmp_path / "m.c")], check=True)
    lines = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True, check=True).stdout.splitlines()
    assert [int(x) for x in lines[:voltages.size]] == [fixedpoint.duty_q(quantised, int(v)) for v in voltages]
    sensors = [tuple(map(int, line.split())) for line in lines[voltages.size:]]
    assert sensors == [(fixedpoint.sensor_q(terms["gap"], int(c), fmt), fixedpoint.sensor_q(terms["current"], int(c), fmt))
                       for c in counts]


@pytest.mark.parametrize("gap_sensor, saturates", [
    ({"gain": "2 V/mm", "offset": "0.3 V"}, False),     # 1.1 mm reads 2.5 V of 3.3 V
    ({"gain": "4 V/mm", "offset": "0.3 V"}, True),      # 4.7 V: beyond the reference
    ({"counts_per_metre": 1e6, "offset_counts": -2000}, True),  # below 0 counts
])
def test_a_sensor_that_cannot_read_the_operating_point_is_warned_about(tmp_path, gap_sensor, saturates):
    data = paper_config_data()
    data["sensors"] = {"adc_bits": 12, "adc_reference": "3.3 V", "gap": gap_sensor,
                       "current": {"sensitivity": "0.206 V/A", "offset": "1.65 V"}}
    d = design(load_config(write_toml(tmp_path, data)))
    found = [w for w in d.warnings if w.startswith("sensors.gap:")]
    assert bool(found) == saturates, d.warnings
    if saturates:
        assert "saturates at the operating point" in found[0] and "1.1 mm" in found[0]
    assert not any(w.startswith("sensors.current:") for w in d.warnings)  # 0 A reads 1.65 V
