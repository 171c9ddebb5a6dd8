"""The sensorless estimator for FPU-less parts (``--fixed``): not yet emitted."""

from __future__ import annotations

from levtune.firmware.c_writer import Writer
from levtune.firmware.sensorless import Plan


def emit(w: Writer, p: Plan, fixed: str) -> list[str]:
    """The fixed-point estimator's section: a comment saying it is not emitted, and a warning."""
    w.comment(f"Sensorless air-gap estimator: NOT EMITTED in {fixed}; levtune emits it in float32 only "
              "(export without --fixed).")
    w.line()
    return [f"sensorless: the estimator is not emitted in {fixed} (float32 only)"]
