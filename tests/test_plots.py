"""``--plot`` of ``sweep-kc`` (pole-zero map, Fig. 11) and of ``design`` (Bode with margins, |S|,
gap step): valid images of the expected size, byte-identical reruns, the marks where they belong,
and matplotlib imported only under --plot."""

from __future__ import annotations

import struct
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import PAPER_CONFIG, run_cli

from levtune.report import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    assert data.rstrip(b"\x00")[-8:-4] == b"IEND"
    return struct.unpack(">II", data[16:24])


def _svg_root(path):
    root = ET.parse(path).getroot()
    assert root.tag.endswith("svg")
    return root


@pytest.mark.parametrize("retune", [False, True], ids=["held", "retuned"])
def test_sweep_plot_png_is_a_valid_image_of_the_expected_size(tmp_path, retune):
    path = tmp_path / "pz.png"
    args = ["--retune"] if retune else []
    result = run_cli("sweep-kc", PAPER_CONFIG, "--plot", path, *args)
    assert result.returncode == 0, result.stderr
    assert "turns real at K_c" in result.stdout  # the table and boundaries still print
    assert _png_size(path) == (800, 600)
    again = tmp_path / "again.png"
    run_cli("sweep-kc", PAPER_CONFIG, "--plot", again, *args)
    assert again.read_bytes() == path.read_bytes()


@pytest.mark.slow
def test_sweep_plot_svg_and_summary(tmp_path):
    path = tmp_path / "pz.svg"
    result = run_cli("sweep-kc", PAPER_CONFIG, "--from", "2", "--to", "20", "--points", "5000",
                     "--summary", "--plot", path)
    assert result.returncode == 0, result.stderr
    root = _svg_root(path)
    assert (root.get("width"), root.get("height")) == ("576pt", "432pt")
    text = path.read_text()
    assert "<dc:date>" not in text  # no timestamp: reruns are identical
    again = tmp_path / "again.svg"
    run_cli("sweep-kc", PAPER_CONFIG, "--from", "2", "--to", "20", "--points", "5000", "--summary",
            "--plot", again)
    assert again.read_bytes() == path.read_bytes()


def test_design_plot_png_and_svg(tmp_path):
    png, svg = tmp_path / "design.png", tmp_path / "design.svg"
    result = run_cli("design", PAPER_CONFIG, "--plot", png)
    assert result.returncode == 0, result.stderr
    assert "verdict" in result.stdout
    assert _png_size(png) == (1200, 900)
    result = run_cli("design", PAPER_CONFIG, "--json", "--plot", svg, "--step", "-1e-4")
    assert result.returncode == 0, result.stderr
    root = _svg_root(svg)
    assert (root.get("width"), root.get("height")) == ("864pt", "648pt")


@pytest.mark.parametrize("config", sorted(PAPER_CONFIG.parent.glob("*.toml")), ids=lambda p: p.stem)
def test_design_plot_of_every_bundled_config(config, captured):
    from levtune.config import load_config
    from levtune.pipeline.run import design

    d = design(load_config(config))
    plots.design_plots(d, "d.png", 1e-4)
    (fig,) = captured
    assert tuple(fig.get_size_inches() * fig.dpi) == (1200, 900)
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert f"PM {d.closed_loop.phase_margin_deg:.1f}°" in texts and "GM upper" in texts


@pytest.mark.parametrize("args, message", [
    (["--plot", "design.pdf"], ".png or .svg"),
    (["--plot", "design.png", "--step", "1e-3"], "outside gap_range"),  # 1.1 + 1 mm > 1.5 mm
    (["--plot", "design.png", "--step", "0"], "non-zero"),
])
def test_design_plot_bad_input_exit_2(tmp_path, args, message):
    result = run_cli("design", PAPER_CONFIG, *args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())


_PROBE = (
    "import sys, runpy; sys.argv = ['levtune'] + sys.argv[1:]\n"
    "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
    "except SystemExit:\n    pass\n"
    "print('MATPLOTLIB', 'matplotlib' in sys.modules, file=sys.stderr)"
)


# a process each: design without and with --plot by default, the others in the slow run
@pytest.mark.parametrize("argv, imported", [
    (["design", str(PAPER_CONFIG)], False),
    pytest.param(["design", str(PAPER_CONFIG), "--json"], False, marks=pytest.mark.slow),
    pytest.param(["sweep-kc", str(PAPER_CONFIG)], False, marks=pytest.mark.slow),
    pytest.param(["sweep-kc", str(PAPER_CONFIG), "--retune", "--json"], False, marks=pytest.mark.slow),
    pytest.param(["sweep-kc", str(PAPER_CONFIG), "--summary", "--plot", "{tmp}/pz.png"], True, marks=pytest.mark.slow),
    (["design", str(PAPER_CONFIG), "--plot", "{tmp}/d.png"], True),
])
def test_matplotlib_only_under_plot(argv, imported, tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    result = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True,
                            timeout=120)
    assert f"MATPLOTLIB {imported}" in result.stderr, result.stderr[-500:]


# ----------------------------------------------------------------------- what is drawn


@pytest.fixture
def captured(monkeypatch):
    """Figures handed to plots.save_figure, kept open for inspection instead of written."""
    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path: figures.append(fig))
    yield figures
    import matplotlib.pyplot as plt

    for fig in figures:
        plt.close(fig)


def test_pole_zero_map_contents(captured, paper_design):
    from levtune.pipeline import kc_sweep
    from levtune.report import sweep as sr

    s = kc_sweep.Sweeper(paper_design)
    sr.plot_pole_zero(s, kc_sweep.kc_grid(), s.boundaries(), "pz.png")
    (fig,) = captured
    ax, bar = fig.axes  # the map and its colour bar
    assert "[rad/s]" in ax.get_xlabel() and "[rad/s]" in ax.get_ylabel()
    assert "K_c" in bar.get_ylabel()
    labels = ax.get_legend_handles_labels()[1]
    assert any("zeros" in label for label in labels)
    assert any("stability boundary" in label for label in labels)
    assert any("stability limit" in label for label in labels)
    assert any("turns real" in label for label in labels)
    poles = ax.collections[0]
    assert poles.get_offsets().shape == (15, 2)  # 5 K_c x 3 poles
    np.testing.assert_array_equal(np.sort(poles.get_array()), np.repeat([2.5, 3, 3.5, 4, 4.5], 3))
    # the stability-limit marks sit on the imaginary axis (the pair crosses there)
    limit_marks = next(c for c, label in zip(ax.collections, labels) if "stability limit" in label)
    offsets = limit_marks.get_offsets()
    on_axis = offsets[np.abs(offsets[:, 1]) > 1]
    assert on_axis.shape[0] == 2 and np.all(np.abs(on_axis[:, 0]) < 1e-6)


def test_design_plot_marks_the_margins(captured, paper_design):
    plots.design_plots(paper_design, "d.png", 1e-4)
    (fig,) = captured
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    a = paper_design.closed_loop
    assert f"PM {a.phase_margin_deg:.1f}°" in texts
    assert f"GM upper {a.gain_margin_upper_db:.2f} dB" in texts
    assert f"GM lower {a.gain_margin_lower_db:.2f} dB" in texts
    assert f"Ms {a.peak_sensitivity:.2f}" in texts
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "|L|  [dB]" in labels and "air gap  [mm]" in labels and "current  [A]" in labels


def test_gain_margin_marks_sit_where_the_margins_are(paper_design):
    from levtune.loop import assembly

    model = assembly.cascade_model(paper_design.gains)
    omega = np.geomspace(2 * np.pi * 0.1, np.pi / model.dt * (1 - 1e-9), 3000)
    crossings = plots._phase_crossings(model, omega, model.loop_gain(omega))
    L = model.loop_gain(crossings)
    np.testing.assert_allclose(np.abs(L.imag) / np.abs(L), 0.0, atol=1e-9)  # phase -180 deg there
    assert np.all(L.real < 0)
    lower, upper = paper_design.closed_loop.gain_interval
    # the loop just fails at k = lower and k = upper: |L| there is 1/k
    assert np.min(np.abs(np.abs(L) * upper - 1)) < 1e-6
    assert np.min(np.abs(np.abs(L) * lower - 1)) < 1e-6
