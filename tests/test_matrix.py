"""The combination matrix: every valid combination of plant model x current loop x gap controller
x outer loop x observer x DOB designs, is analysed as run, reports (tables and --json) and
exports (every target, float32, q15 and q31); where it is stable as run, its exported header
passes the QEMU Cortex-M7 PIL check bit for bit. Every invalid combination is refused with the
rule that forbids it: exit 2, the key and the reason named.

The combinations are generated, not listed: tests/matrix.py forms the product of the choices and
splits it by its rule table (matrix.RULES), and builds each config from the bundled configs'
actuators and loop timings (see that module). The default test run takes the part of each list
in which every pair of choices occurs (matrix.pairwise) and the PIL check of the paper's
actuator; ``-m slow`` runs the rest (tests/slow.py).
"""

from __future__ import annotations

import io
import json
import math
import re

import conftest
import matrix as M  # before numpy: it keeps BLAS single-threaded (see tests/matrix.py)
import numpy as np
import pytest
import slow
from pil import c_float_array, compile_cortex_m7, parse_float32_lines, run_qemu, require
from rich.console import Console
from test_pil_controllers import expected, pil_inputs

from levtune import report
from levtune.config import parse_config
from levtune.errors import ConfigError, UnstableDesignError
from levtune.firmware import controllers, fixedpoint, header, settings, vendor
from levtune.pipeline.run import design

COMBOS = M.combinations()
VALID = [c for c in COMBOS if not M.violations(c)]
INVALID = [c for c in COMBOS if M.violations(c)]
FIXED = (None, "q15", "q31")
PIL_STEPS = 120
"""Samples per block in the PIL check: a quarter each of small motion, the first argument far up
(upper clamp), far down (lower clamp), and small motion again (see pil_inputs)."""
SLOWER = 10.0
"""The unstable twins: the outermost loop sampled this much slower."""


def combo_id(combo: M.Combo) -> str:
    return combo.id


_CONFIGS: dict = {}


def config(combo: M.Combo, slower: float = 1.0):
    key = (combo, slower)
    if key not in _CONFIGS:
        _CONFIGS[key] = parse_config(M.config_text(combo, slower), file=f"{combo.id}.toml")
    return _CONFIGS[key]


def stable_as_run(d) -> bool:
    current = d.current_loop_analysis
    return bool(d.closed_loop.stable and (current is None or current.stable))


@pytest.fixture
def shared_quantisation(monkeypatch):
    """fixedpoint.quantise(design, fmt) and vendor.arm_pid(design) depend on the design alone, not
    on the target: compute them once per design instead of once per target (the headers are the
    same; the matrix renders 9 headers per combination)."""
    for module, name in ((fixedpoint, "quantise"), (vendor, "arm_pid")):
        original, memo = getattr(module, name), {}

        def cached(first, *rest, _original=original, _memo=memo):
            key = (id(first), *rest)
            if key not in _memo:
                _memo[key] = (first, _original(first, *rest))
            return _memo[key][1]

        monkeypatch.setattr(module, name, cached)


# ---------------------------------------------------------------------------------------------
# The rules


def test_the_rules_split_the_whole_product():
    dimensions = {"plant": list(M.PLANTS), "current": M.CURRENT_LOOPS, "gap": M.GAP_CONTROLLERS,
                  "outer": M.OUTER_LOOPS, "observer": M.OBSERVER, "dob": M.DOB}
    assert len(set(COMBOS)) == len(COMBOS) == math.prod(len(v) for v in dimensions.values())
    assert len(VALID) + len(INVALID) == len(COMBOS)
    for rule in M.RULES:
        assert any(rule.forbids(c) for c in COMBOS), rule.text
    # every choice is part of some valid combination, except both outer loops at once
    for name, choices in dimensions.items():
        for choice in choices:
            if (name, choice) != ("outer", "zero_current+zero_power"):
                assert any(getattr(c, name) == choice for c in VALID), (name, choice)
    assert {c.kind for c in VALID} == {"paper-cascade", "cdm-cascade", "state-feedback", "zero-power"}


# ---------------------------------------------------------------------------------------------
# Valid combinations: design, as-run analysis, report, export


def check_design_report_export(combo: M.Combo, slower: float = 1.0) -> bool:
    """The checks every valid combination passes, stable or not; returns whether it is stable
    as run. The headers are rendered from the design the report shows: export-header's design
    skips the reference models, which changes only the marginal warning in the header comment
    (it cites the idealised model); that design is the one the PIL check renders, and its
    refusal without --force is checked here."""
    cfg = config(combo, slower)
    d = design(cfg, allow_unstable=True)
    assert d.kind == combo.kind
    a = d.closed_loop
    assert a is not None and len(a.poles) and np.all(np.isfinite(a.poles))
    stable = stable_as_run(d)
    assert any("UNSTABLE as run" in w for w in d.warnings) == (not stable)

    # tables and --json
    out = io.StringIO()
    console = Console(file=out, width=120, highlight=False, color_system=None)
    for table in report.design_tables(d):
        console.print(table)
    verdict = report.design_verdict(d)
    console.print(verdict)
    assert out.getvalue().strip()
    assert ("UNSTABLE" in verdict) == (not a.stable), verdict
    data = json.loads(json.dumps(report.jsonable(report.design_json(d)), allow_nan=False))
    assert data["kind"] == combo.kind
    assert data["closed_loop"]["stable"] is bool(a.stable)
    for section, present in (("current_loop", combo.current is not None), ("zero_current", combo.zero_current),
                             ("zero_power", combo.zero_power), ("observer", combo.observer),
                             ("dob", combo.dob)):
        assert bool(data.get(section)) == present, section

    if not stable:  # refused without allow_unstable / --force, naming a key
        with pytest.raises(UnstableDesignError) as refused:
            design(cfg)
        assert refused.value.key and "unstable" in refused.value.message
        with pytest.raises(ConfigError, match="--force"):
            header.design_for_export(cfg)
        forced = header.design_for_export(cfg, force=True)
        assert not stable_as_run(forced)

    # export: every target, float32 and fixed point
    assert set(controllers.blocks(d)) == combo.blocks
    for target in settings.TARGETS:
        for fixed in FIXED:
            chosen = settings.settings_for(cfg, target=target, fixed=fixed, force=not stable)
            h = header.render(d, config_name="matrix.toml", settings=chosen)
            for name in combo.blocks:
                assert f"levtune_{name}_step(" in h.text, (target, fixed, name)
            assert ("FORCED EXPORT" in h.text) == (not stable)
            if not stable:
                with pytest.raises(ConfigError, match="--force"):
                    header.render(d, config_name="matrix.toml",
                                  settings=settings.settings_for(cfg, target=target, fixed=fixed))
    return stable


@pytest.mark.parametrize("combo", slow.split(VALID, M.pairwise(VALID), ids=combo_id))
def test_valid_combination_designs_reports_and_exports(combo, shared_quantisation):
    check_design_report_export(combo)


def _most_parts(kind):
    """The first valid combination of ``kind`` with the most optional parts."""
    return max((c for c in VALID if c.kind == kind), key=lambda c: c.observer + c.dob + c.zero_current)


@pytest.mark.parametrize("kind", ["paper-cascade", "cdm-cascade", "state-feedback", "zero-power"])
def test_unstable_as_run_still_designs_reports_and_exports_with_force(kind, shared_quantisation):
    # The same combination sampled ten times slower is unstable as run: it designs with
    # allow_unstable, reports the instability, is refused without --force and exports with it.
    combo = _most_parts(kind)
    assert not check_design_report_export(combo, SLOWER), combo.id


# ---------------------------------------------------------------------------------------------
# Invalid combinations: refused by the rule, through the CLI


@pytest.fixture(scope="module")
def config_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("matrix")


def run_cli(*args) -> tuple[int, str]:
    """``levtune ARGS`` in-process (conftest.run_cli); (exit code, what it printed on stderr)."""
    result = conftest.run_cli(*args)
    return result.returncode, result.stderr


@pytest.mark.parametrize("combo", slow.split(INVALID, M.pairwise(INVALID), ids=combo_id))
def test_invalid_combination_is_refused_by_its_rule(combo, config_dir):
    path = config_dir / (combo.id.replace("/", "__") + ".toml")
    path.write_text(M.config_text(combo), encoding="utf-8")
    code, message = run_cli("design", path)
    assert code == 2, (code, message)
    head = f"error: {path}: "
    assert message.startswith(head), message
    first, *lines = message[len(head):].rstrip("\n").split("\n")
    if lines:  # several problems: "N problems:", then "  key: reason" each
        assert first == f"{len(lines)} problems:", message
        problems = [line.removeprefix("  ").partition(": ") for line in lines]
    else:
        problems = [first.partition(": ")]
    rules = M.violations(combo)
    for key, _, reason in problems:  # every problem listed is one of the rules the combination breaks
        assert any(r.key == key and r.words in reason for r in rules), (
            f"{key}: {reason}\nforbidden by: " + "; ".join(f"{r.key} ({r.words!r})" for r in rules))
    assert not re.search(r"\bnan\b", message, re.IGNORECASE), message


# ---------------------------------------------------------------------------------------------
# PIL: the stable combinations' generic float32 headers on the Cortex-M7, one image per plant


def _block_runner(prefix: str, block, inputs) -> str:
    """A C function running ``block`` of the header with ``prefix`` on ``inputs``, printing a
    '# prefix block' line and one pil_emit line per step (the duty cycle after the current
    loop's voltage, as test_pil_controllers.driver)."""
    name = f"{prefix}{block.name}"
    n = len(next(iter(inputs.values())))
    outs = len(block.outputs) + (1 if block.name == "current" else 0)
    arrays = "".join(c_float_array(f"{name}_in_{a}", inputs[a]) for a in block.arg_names)
    args = ", ".join(f"{name}_in_{a}[k]" for a in block.arg_names)
    call = (f"out[0] = {name}_step(&s, {args});" if len(block.outputs) == 1
            else f"{name}_step(&s, {args}, out);")
    duty = f"\n        out[{outs - 1}] = {prefix}duty_from_voltage(out[0]);" if block.name == "current" else ""
    return (f"{arrays}static void run_{name}(void)\n{{\n    {name}_state s;\n    size_t k;\n"
            f"    {name}_init(&s);\n    printf(\"# {name}\\n\");\n    for (k = 0; k < {n}; ++k) {{\n"
            f"        float out[{outs}];\n        {call}{duty}\n        pil_emit(out, {outs});\n    }}\n}}\n")


def _sections(text: str) -> dict[str, str]:
    sections, current = {}, None
    for line in text.splitlines():
        if line.startswith("# "):
            current = line[2:].strip()
            sections[current] = []
        elif current is not None:
            sections[current].append(line)
    return {k: "\n".join(v) for k, v in sections.items()}


@pytest.mark.slow
@pytest.mark.parametrize("plant", slow.split(M.PLANTS, ["hybrid-circuit"]))
def test_stable_combinations_pass_the_cortex_m7_pil_check(plant, tmp_path):
    require("cortex-m7")
    cases, sources, runners, calls = [], {}, [], []
    for i, combo in enumerate(c for c in VALID if c.plant == plant):
        d = header.design_for_export(config(combo), force=True)  # what export-header exports
        if not stable_as_run(d):
            continue
        prefix = f"m{i:02d}_"
        sources[f"{prefix}controller.h"] = header.render(
            d, config_name="matrix.toml", settings=settings.Settings(prefix=prefix)).text
        for block in controllers.blocks(d).values():
            inputs = pil_inputs(d, block, steps=PIL_STEPS, seed=12 + i)
            runners.append(_block_runner(prefix, block, inputs))
            calls.append(f"    run_{prefix}{block.name}();")
            cases.append((combo, f"{prefix}{block.name}", expected(d, block, inputs)))
    assert cases, f"no combination of {plant} is stable as run"
    includes = "".join(f'#include "{name}"\n' for name in sources)
    main_c = (f'#include "pil_io.h"\n{includes}{"".join(runners)}'
              f"int main(void)\n{{\n{chr(10).join(calls)}\n    return 0;\n}}\n")
    sections = _sections(run_qemu(compile_cortex_m7(sources, main_c, tmp_path), timeout=120))
    assert set(sections) == {name for _, name, _ in cases}
    failures = []
    for combo, name, wanted in cases:
        actual = parse_float32_lines(sections.get(name, ""))
        if actual.shape != wanted.shape or not np.array_equal(actual.view(np.uint32), wanted.view(np.uint32)):
            bad = (np.argwhere(actual.view(np.uint32) != wanted.view(np.uint32))[:1].tolist()
                   if actual.shape == wanted.shape else f"shape {actual.shape} vs {wanted.shape}")
            failures.append(f"{combo.id} {name}: first difference {bad}")
    assert not failures, "\n".join(failures)
