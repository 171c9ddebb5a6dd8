"""Tests of the processor-in-the-loop harness in tests/pil.py."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from pil import (
    TARGETS,
    CompileError,
    RunError,
    build_and_run,
    c_float_array,
    c_float_literal,
    compile_cortex_m7,
    parse_float32_lines,
    require,
)

IIR_A = np.float32(0.9512294)
IIR_B = np.float32(0.0487706)
IIR_STEPS = 1000

IIR_HEADER = f"""#ifndef IIR_H
#define IIR_H
#include <math.h>

typedef struct {{
    float y;
}} iir_state;

/* First-order IIR plus a square root and a division, all float32. */
static inline void iir_step(iir_state *state, float x, float out[3])
{{
    state->y = {c_float_literal(IIR_A)} * state->y + {c_float_literal(IIR_B)} * x;
    out[0] = state->y;
    out[1] = sqrtf(fabsf(state->y) + 1.0f);
    out[2] = state->y / out[1];
}}
#endif
"""

IIR_DRIVER_BODY = """
int main(void)
{
    iir_state state = {0.0f};
    size_t k;
    for (k = 0; k < sizeof inputs / sizeof inputs[0]; ++k) {
        float out[3];
        iir_step(&state, inputs[k], out);
        pil_emit(out, 3);
    }
    return 0;
}
"""



def iir_inputs() -> np.ndarray:
    """Deterministic float32 input sequence for the IIR test."""
    return np.random.default_rng(1234).normal(0.0, 10.0, IIR_STEPS).astype(np.float32)


def iir_driver(inputs: np.ndarray) -> str:
    """Return the C driver feeding `inputs` through iir_step."""
    return (
        '#include "pil_io.h"\n#include "iir.h"\n'
        + c_float_array("inputs", inputs)
        + IIR_DRIVER_BODY
    )


def iir_reference(inputs: np.ndarray) -> np.ndarray:
    """numpy float32 reference of iir_step over `inputs`, shape (steps, 3)."""
    y = np.float32(0.0)
    ys = np.empty_like(inputs)
    for k, x in enumerate(inputs):
        y = IIR_A * y + IIR_B * x
        ys[k] = y
    roots = np.sqrt(np.abs(ys) + np.float32(1.0))
    return np.column_stack([ys, roots, ys / roots])


def bits(array: np.ndarray) -> np.ndarray:
    """View a float32 array as its uint32 bit patterns."""
    return np.ascontiguousarray(array, dtype=np.float32).view(np.uint32)


def emit_driver(array_c: str, count: int) -> str:
    """Return a driver printing the `values` array as one output line."""
    return (
        '#include "pil_io.h"\n'
        + array_c
        + f"int main(void)\n{{\n    pil_emit(values, {count});\n    return 0;\n}}\n"
    )


@pytest.mark.parametrize("target", TARGETS)
def test_iir_matches_float32_reference_bit_exactly(target, tmp_path):
    require(target)
    inputs = iir_inputs()
    output = build_and_run(target, {"iir.h": IIR_HEADER}, iir_driver(inputs), tmp_path)
    actual = parse_float32_lines(output)
    assert actual.shape == (IIR_STEPS, 3)
    np.testing.assert_array_equal(bits(actual), bits(iir_reference(inputs)))


@pytest.mark.parametrize("target", TARGETS)
def test_float_literals_round_trip_exactly(target, tmp_path):
    require(target)
    special = np.array(
        [0.0, -0.0, 1.0, 0.1, 1e-45, -1.1754942e-38, 1.1754944e-38, 3.4028235e38],
        dtype=np.float32,
    )
    random_bits = np.random.default_rng(7).integers(0, 2**32, 56, dtype=np.uint32)
    randoms = random_bits.view(np.float32)
    values = np.concatenate([special, randoms[np.isfinite(randoms)]])
    driver = emit_driver(c_float_array("values", values), values.size)
    actual = parse_float32_lines(build_and_run(target, {}, driver, tmp_path))
    np.testing.assert_array_equal(bits(actual), bits(values[np.newaxis, :]))


def test_cortex_m7_uses_hardware_float_without_fma(tmp_path):
    require("cortex-m7")
    if shutil.which("arm-none-eabi-objdump") is None:
        pytest.skip(reason="'arm-none-eabi-objdump' not found")
    elf = compile_cortex_m7({"iir.h": IIR_HEADER}, iir_driver(iir_inputs()), tmp_path)
    disassembly = subprocess.run(
        ["arm-none-eabi-objdump", "-d", str(elf)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    main = disassembly.split("<main>:")[1].split("\n\n")[0]
    for instruction in ("vmul.f32", "vsqrt.f32", "vdiv.f32"):
        assert instruction in main
    for fused in ("vfma", "vfms", "vfnma", "vfnms", "__aeabi_f"):
        assert fused not in main


C_RUNTIME_DRIVER = r"""#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int initialised = 42;
static int zeroed[64];

int main(void)
{
    volatile float third = 1.0f / 3.0f;
    double *heap = malloc(16 * sizeof *heap);
    size_t i;
    int zero_sum = 0;
    if (heap == NULL) {
        return 2;
    }
    for (i = 0; i < 64; ++i) {
        zero_sum += zeroed[i];
    }
    heap[0] = (double)third * 3.0;
    printf("%d %d %.9g %.17g %s\n", initialised, zero_sum, third, heap[0],
           strchr("abc", 'b'));
    free(heap);
    return 0;
}
"""


@pytest.mark.parametrize("target", TARGETS)
def test_c_runtime_initialises_data_bss_heap_and_printf(target, tmp_path):
    require(target)
    output = build_and_run(target, {}, C_RUNTIME_DRIVER, tmp_path)
    assert output == "42 0 0.333333343 1.0000000298023224 bc\n"


@pytest.mark.parametrize("target", TARGETS)
def test_nonzero_return_from_main_is_reported(target, tmp_path):
    require(target)
    driver = """#include <stdio.h>
int main(void)
{
    puts("partial");
    return 3;
}
"""
    with pytest.raises(RunError, match="exited with code 3") as info:
        build_and_run(target, {}, driver, tmp_path)
    assert info.value.stdout == "partial\n"


@pytest.mark.parametrize(
    ("target", "status"),
    [("host", "killed by SIGILL"), ("cortex-m7", "exited with code 131")],
)
def test_fault_is_reported(target, status, tmp_path):
    require(target)
    driver = "int main(void)\n{\n    __builtin_trap();\n    return 0;\n}\n"
    with pytest.raises(RunError, match=status) as info:
        build_and_run(target, {}, driver, tmp_path)
    if target == "cortex-m7":
        assert "pil: fatal exception 0x00000003" in info.value.stderr


def test_hung_target_times_out(tmp_path):
    require("cortex-m7")
    driver = """int main(void)
{
    volatile int spin = 1;
    while (spin) {
    }
    return 0;
}
"""
    with pytest.raises(RunError, match="timed out"):
        build_and_run("cortex-m7", {}, driver, tmp_path, timeout=1)


@pytest.mark.parametrize("target", TARGETS)
def test_compiler_warnings_are_errors(target, tmp_path):
    require(target)
    driver = "int main(void)\n{\n    int unused;\n    return 0;\n}\n"
    with pytest.raises(CompileError, match="unused variable"):
        build_and_run(target, {}, driver, tmp_path)


def test_parse_rejects_malformed_output():
    with pytest.raises(ValueError, match="not float32 hex words"):
        parse_float32_lines("3f800000 1.0\n")
    with pytest.raises(ValueError, match="columns"):
        parse_float32_lines("3f800000\n3f800000 3f800000\n")


def test_parse_skips_comments_and_blank_lines():
    parsed = parse_float32_lines("# header\n\n3f800000 c0000000\n")
    np.testing.assert_array_equal(parsed, np.array([[1.0, -2.0]], dtype=np.float32))


def test_c_float_array_shapes_and_errors():
    assert c_float_array("m", [[1.0, 2.0]]) == (
        "static const float m[1][2] = {\n    {0x1p+0f, 0x1p+1f},\n};\n"
    )
    with pytest.raises(ValueError):
        c_float_array("m", [])
    with pytest.raises(ValueError):
        c_float_array("not valid", [1.0])
    with pytest.raises(ValueError):
        c_float_literal(np.inf)
