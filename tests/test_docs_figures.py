"""The design figures of the documentation are levtune's: each is read out of the page that
quotes it and compared with the design it describes, to the digits the page prints (the thesis
table and the observer and DOB on the paper actuator in docs/thesis-designs.md, the paper design
as run and idealised and its disk margin in docs/design.md)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import CONFIGS, config_variant, docs_page

import levtune
from levtune.errors import ConfigError

THESIS = docs_page("thesis-designs.md")
DESIGN = docs_page("design.md")


def thesis_rows() -> list[tuple[str, str]]:
    """(config stem, "as run at 2 ms" cell) of each row of the thesis-designs table."""
    rows = re.findall(r"^\| `configs/([\w-]+)\.toml` \|[^|]*\| ([^|]+) \|$", THESIS, re.M)
    assert len(rows) == 5, rows
    return rows


@pytest.mark.parametrize("stem, cell", thesis_rows(), ids=lambda v: v if v.startswith("ahmed") else "")
def test_thesis_table_is_the_design_as_run(stem, cell):
    d = levtune.design((CONFIGS / f"{stem}.toml").read_text(encoding="utf-8"))
    figures = re.match(r"PM (\d+)°, Ms ([\d.]+)", cell)
    assert figures, cell
    assert figures.group(1) == f"{d.closed_loop.phase_margin_deg:.0f}"
    assert figures.group(2) == f"{d.closed_loop.peak_sensitivity:.1f}"
    if stem == "ahmed2016-sensorless":
        age = d.loop_parts.gap_age * d.loop_parts.dt
        assert f"read {age * 1e3:.2f} ms old" in cell


def test_paper_design_as_run_against_idealised():
    text = re.search(r"The paper's own applied design is such a case: ([\d.]+)° and Ms ([\d.]+) as run, "
                     r"against ([\d.]+)°\s+idealised", DESIGN)
    assert text, "docs/design.md lost the paper design's figures"
    d = levtune.design(config_variant())
    assert text.group(1) == f"{d.closed_loop.phase_margin_deg:.0f}"
    assert text.group(2) == f"{d.closed_loop.peak_sensitivity:.2f}"
    assert text.group(3) == f"{d.closed_loop_paper.phase_margin_deg:.1f}"


def test_paper_disk_margins():
    text = re.search(r"design as run has α = ([\d.]+) at ([\d.]+) Hz: ±([\d.]+) dB with ±([\d.]+)° at once, "
                     r"against ([\d.]+) \(±([\d.]+) dB,\s+±([\d.]+)°\) for the idealised model", DESIGN)
    assert text, "docs/design.md lost the disk-margin sentence"
    d = levtune.design(config_variant())
    run, ideal = d.closed_loop, d.closed_loop_paper
    assert text.groups() == (f"{run.disk_margin:.3f}", f"{run.disk_margin_freq / (2 * np.pi):.1f}",
                             f"{run.disk_gain_margin_db:.2f}", f"{run.disk_phase_margin_deg:.1f}",
                             f"{ideal.disk_margin:.3f}", f"{ideal.disk_gain_margin_db:.2f}",
                             f"{ideal.disk_phase_margin_deg:.1f}")


def test_observer_and_dob_on_the_paper_actuator():
    text = re.search(r"`\[observer\] tau = ([\d.]+)` raises the as-run phase\s+margin from ([\d.]+)° to "
                     r"([\d.]+)° \(Ms ([\d.]+) → ([\d.]+)\); `\[dob\] tau = ([\d.]+)` lowers it to ([\d.]+)°, and\s+"
                     r"`tau = ([\d.]+)` is refused", THESIS)
    assert text, "docs/thesis-designs.md lost the observer/DOB sentence"
    observer, pm, pm_obs, ms, ms_obs, dob, pm_dob, refused = text.groups()
    plain = levtune.design(config_variant()).closed_loop
    with_observer = levtune.design(config_variant(**{"observer.tau": float(observer)})).closed_loop
    with_dob = levtune.design(config_variant(**{"dob.tau": float(dob)})).closed_loop
    assert (pm, ms) == (f"{plain.phase_margin_deg:.1f}", f"{plain.peak_sensitivity:.2f}")
    assert (pm_obs, ms_obs) == (f"{with_observer.phase_margin_deg:.1f}", f"{with_observer.peak_sensitivity:.2f}")
    assert pm_dob == f"{with_dob.phase_margin_deg:.1f}"
    with pytest.raises(ConfigError, match="unstable"):
        levtune.design(config_variant(**{"dob.tau": float(refused)}))
