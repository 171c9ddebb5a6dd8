"""What ``levtune simulate`` writes besides the metrics: the noise it actually added, the CSV
of the traces (streamed, decimated), the progress bar, and the Monte Carlo summary."""

from __future__ import annotations

import json

import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli

NOISY = """
[sensors]
adc_bits = 12

[sensors.gap]
counts_per_metre = 1e6
noise = "50 um"

[sensors.current]
counts_per_ampere = 372
noise = "30 mA"
"""


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """The Table 4.3 config (observer and DOB) with noisy sensors."""
    text = (CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8").split("[requirements]")[0]
    path = tmp_path_factory.mktemp("noise") / "noisy.toml"
    path.write_text(text + NOISY, encoding="utf-8")
    return path


def _noise(*args):
    result = run_cli("simulate", *args, "--step", "0.1 mm", "--duration", "0.02", "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["noise"]


def test_the_json_reports_the_noise_actually_added(noisy):
    assert _noise(PAPER_CONFIG) == {"applied": False, "gap": 0.0, "current": 0.0}  # no [sensors]: none
    assert _noise(noisy) == {"applied": True, "gap": 50e-6, "current": 0.03}
    assert _noise(noisy, "--no-noise") == {"applied": False, "gap": 0.0, "current": 0.0}


def test_the_table_title_says_the_noise(noisy):
    shown = run_cli("simulate", noisy, "--step", "0.1 mm", "--duration", "0.02")
    assert "noise σ_x 50 µm, σ_i 30 mA" in " ".join(shown.stdout.split())
    quiet = run_cli("simulate", PAPER_CONFIG, "--step", "0.1 mm", "--duration", "0.02")
    assert "no noise" in " ".join(quiet.stdout.split())


def test_with_the_estimator_in_the_loop_no_noise_is_added_to_the_gap_it_reads():
    from levtune.config import load_config
    from levtune.pipeline.run import design
    from levtune.simulation.traces import Options, applied_noise

    d = design(load_config(CONFIGS / "ahmed2016-sensorless.toml"), reference_models=False)
    gap, current = applied_noise(d, Options(pwm="averaged"))
    assert gap > 0 and current > 0  # the analysed model of the estimate: the gap plus its noise
    assert applied_noise(d, Options(pwm="switched")) == (0.0, current)  # the estimator on the noisy current


def _direct_csv(result, decimate=1):
    """The CSV by its definition, one cell at a time (9 significant digits, NaN empty, flags 0/1)."""
    import numpy as np

    def cell(v):
        if isinstance(v, (bool, np.bool_)):
            return str(int(v))
        return "" if not np.isfinite(v) else f"{float(v):.9g}"

    lines = ["scenario,t,gap,gap_ref,gap_meas,velocity,current,i_meas,command,voltage,energy,saturated,contact,payload,"
             "force"]
    for run in result.runs:
        tr = run.traces
        columns = [tr.t, tr.gap[0], tr.gap_ref, tr.gap_meas[0], tr.velocity[0], tr.current[0], tr.i_meas[0],
                   tr.command[0], tr.voltage[0], tr.energy[0], tr.saturated[0], tr.contact[0], tr.payload, tr.force]
        for row in list(zip(*columns))[::decimate]:
            lines.append(run.inputs.name + "," + ",".join(cell(v) for v in row))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("file, decimate", [("rickwaertz2021.toml", 1), ("ahmed2016-state-feedback.toml", 3)])
def test_the_streamed_csv_is_the_definition_in_chunks(monkeypatch, file, decimate):
    from levtune.commands import simulate as sim
    from levtune.config import Scenario, load_config
    from levtune.report import simulate as report

    result = sim.simulate(load_config(CONFIGS / file), [
        ("--lift-off", Scenario(kind="lift-off", duration=0.03)),
        ("--step", Scenario(kind="step", step=1e-4, duration=0.02))])
    monkeypatch.setattr(report, "CSV_CHUNK", 7)  # chunk edges everywhere, held values across them
    text = report.traces_csv(result, decimate)
    assert text == _direct_csv(result, decimate)
    assert len(text.splitlines()) == 1 + report.csv_rows(result, decimate)


@pytest.mark.slow
def test_the_csv_memory_stays_flat_in_the_duration():
    import tracemalloc

    from levtune.commands import simulate as sim
    from levtune.config import Scenario, load_config
    from levtune.report import simulate as report

    config = load_config(PAPER_CONFIG)
    peaks = []
    for duration in (1.0, 5.0):
        result = sim.simulate(config, [("--step", Scenario(kind="step", step=1e-4, duration=duration))])
        tracemalloc.start()
        report.write_traces_csv(_Sink(), result)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 1.3 * peaks[0], peaks  # five times the samples, not five times the memory


class _Sink:
    """A file that keeps nothing of what is written (the text written is not the writer's memory)."""

    def write(self, text):
        pass


def test_decimate_writes_every_nth_sample(tmp_path):
    out = tmp_path / "x.csv"
    result = run_cli("simulate", PAPER_CONFIG, "--step", "0.1 mm", "--duration", "0.05", "--csv", out,
                     "--decimate", "10")
    assert result.returncode == 0, result.stderr
    rows = out.read_text().splitlines()
    assert len(rows) == 1 + 100  # 1000 samples of 50 us
    assert [float(r.split(",")[1]) for r in rows[1:4]] == [0.0, 5e-4, 1e-3]


@pytest.mark.parametrize("args, text", [(("--decimate", "0", "--csv", "{tmp}/x.csv"), "1 (every sample) or more"),
                                        (("--decimate", "5"), "give --csv FILE")])
def test_a_bad_decimate_is_refused_and_writes_nothing(tmp_path, args, text):
    args = [a.format(tmp=tmp_path) for a in args]
    result = run_cli("simulate", PAPER_CONFIG, "--step", "0.1 mm", *args)
    assert result.returncode == 2 and "--decimate" in result.stderr and text in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_long_stages_show_on_a_progress_bar(monkeypatch):
    from levtune.commands import simulate as sim
    from levtune.config import Scenario, load_config
    from levtune.simulation import scalar, traces

    config = load_config(PAPER_CONFIG)
    given = [("--step", Scenario(kind="step", step=1e-4, duration=0.5))]
    with sim.Stages(show=True) as stages:
        sim.simulate(config, given, stages=stages)
        assert stages.tasks == []  # 10 000 samples of the kernel (or the Python path): well under a second
    monkeypatch.setattr(sim, "PROGRESS_AFTER", 0.0)
    with sim.Stages(show=True) as stages:
        sim.simulate(config, given, stages=stages)
        assert stages.tasks == [("simulating step", 10000, 10000)]
    with sim.Stages(show=False) as stages:
        assert stages.stage("x", 10, 1e9) is None
    seen = []  # the Python path reports as it goes
    result = sim.simulate(config, given)
    scalar.simulate(result.design, result.table, result.runs[0].inputs, progress=seen.append)
    assert seen == [*range(0, 10000, traces.PROGRESS_EVERY), 10000]


ENVELOPE = """
[envelope]
payload = [0.0, 2.0]
temperature = [20.0, 60.0]

[envelope.tolerances]
resistance = 0.05
inductance = 0.05
"""


@pytest.mark.parametrize("requirement, share", [("", "no share of runs meeting the requirements"),
                                                ("max_overshoot = 5.0\n", "% of the 16 runs meet the requirements")])
def test_the_monte_carlo_summary_fits_80_columns_and_gives_the_share(tmp_path, requirement, share):
    from levtune.report import simulate as report

    text = PAPER_CONFIG.read_text(encoding="utf-8").replace("step_gap = 0.1e-3", requirement + "step_gap = 0.1e-3")
    config = tmp_path / "paper.toml"
    config.write_text(text + ENVELOPE, encoding="utf-8")
    result = run_cli("simulate", config, "--step", "0.1 mm", "--duration", "0.03", "--monte-carlo", "16")
    assert result.returncode == 0, result.stderr
    summary = result.stdout[result.stdout.index("Monte Carlo: 16 runs"):]
    assert max(len(line) for line in summary.splitlines()) <= 80 and "…" not in summary
    for name, label, _ in report.ROWS:  # every label whole, its unit with it
        assert any(line.lstrip().startswith(label) for line in summary.splitlines()), label
    assert "final gap [mm]" in summary and "overshoot [%]" in summary
    assert share in " ".join(summary.split())


def test_a_row_shares_one_prefix_and_four_digits_of_its_largest_value():
    import math

    from levtune.report.simulate import row_scale

    assert row_scale([1.25e-4, 2.5e-5, math.nan], "m") == (1e-6, "µm", 1)  # 125.0, 25.0 µm
    assert row_scale([0.657, 0.0123], "%") == (0.01, "%", 2)  # 65.70 %, 1.23 %
    assert row_scale([0.25, 1.0], "") == (1.0, "", 3)
    assert row_scale([math.nan], "s") == (1.0, "s", 3)
