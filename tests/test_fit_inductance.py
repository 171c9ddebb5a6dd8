"""``levtune fit-inductance DATA.csv [-o FILE.toml]`` and measured points
in ``[actuator.inductance]``: the rational profile of thesis Eq. 2.23 with ERRATA 001-1's p2."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from conftest import CONFIGS, run_cli

from levtune.commands.fit_inductance import read_points
from levtune.config import load_config
from levtune.errors import ConfigError
from levtune.pipeline.run import design
from levtune.plant.profile import RationalInductance

# Eq. 2.23 with ERRATA 001-1 (p2 = 9.267e-5, printed 9.267e-3).
FIT = RationalInductance(0.0151, 9.267e-5, 0.0008391)


def write_csv(path, gaps_mm, inductances_mh, header="gap [mm], inductance [mH]"):
    lines = ([header] if header else []) + [f"{x:.6g}, {L:.9g}" for x, L in zip(gaps_mm, inductances_mh)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def thesis_points(n=13, noise=0.0, seed=2016):
    """The thesis data base: 0-12 mm (Sec. 2.3), generated from the corrected fit."""
    x = np.linspace(0.0, 12.0, n)
    rng = np.random.default_rng(seed)
    return x, FIT.inductance(x * 1e-3) * 1e3 * (1 + noise * rng.standard_normal(n))


def test_fit_recovers_the_thesis_profile_and_writes_the_section(tmp_path):
    # Exact points of Eq. 2.23: the coefficients come back, L(8 mm) = 24.1 mH (Sec. 4.1.7).
    data = write_csv(tmp_path / "L.csv", *thesis_points())
    out = tmp_path / "inductance.toml"
    result = run_cli("fit-inductance", data, "-o", out)
    assert result.returncode == 0, result.stderr
    for word in ("p1", "p2", "q1", "rms residual", "inverse x = f(L)", "(p2 − q1·L)/(L − p1)"):
        assert word in result.stdout, word
    section = tomllib.loads(out.read_text(encoding="utf-8"))["actuator"]["inductance"]
    np.testing.assert_allclose([section["p1"], section["p2"], section["q1"]],
                               [FIT.p1, FIT.p2, FIT.q1], rtol=1e-6)
    fitted = RationalInductance(section["p1"], section["p2"], section["q1"])
    assert float(fitted.inductance(8e-3)) == pytest.approx(24.1e-3, rel=0.01)
    first = out.read_bytes()
    again = run_cli("fit-inductance", data, "-o", out)  # byte-identical, may overwrite its own file
    assert again.returncode == 0 and out.read_bytes() == first


def test_written_section_designs_like_the_coefficients(tmp_path):
    # The written section pasted into the Table 3.1 config gives the same PD gains.
    data = write_csv(tmp_path / "L.csv", *thesis_points(noise=5e-4))
    out = tmp_path / "inductance.toml"
    assert run_cli("fit-inductance", data, "-o", out).returncode == 0
    section = out.read_text(encoding="utf-8").split("[actuator.inductance]")[1]
    base = (CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8")
    head, rest = base.split("[actuator.inductance]")
    tail = rest[rest.index("[actuator.coil]"):]
    config = tmp_path / "pd.toml"
    config.write_text(head + "[actuator.inductance]" + section + "\n" + tail, encoding="utf-8")
    fitted, printed = design(load_config(config)), design(load_config(CONFIGS / "ahmed2016-pd.toml"))
    assert fitted.gap_loop.pd.k_p == pytest.approx(printed.gap_loop.pd.k_p, rel=0.01)
    assert fitted.gap_loop.pd.k_d == pytest.approx(printed.gap_loop.pd.k_d, rel=0.01)


def test_points_in_the_config_are_fitted_by_the_design(tmp_path):
    # [actuator.inductance] points = [[gap, L], ...] (SI): levtune fits them (no scipy.optimize).
    x, L = thesis_points(n=9)
    points = ", ".join(f"[{a * 1e-3:.9g}, {b * 1e-3:.9g}]" for a, b in zip(x, L))
    base = (CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8")
    head, rest = base.split("[actuator.inductance]")
    tail = rest[rest.index("[actuator.coil]"):]
    config = tmp_path / "points.toml"
    config.write_text(head + f"[actuator.inductance]\npoints = [{points}]\n\n" + tail, encoding="utf-8")
    d = design(load_config(config))
    assert d.operating_point.inductance == pytest.approx(float(FIT.inductance(8e-3)), rel=1e-6)
    assert d.gap_loop.pd.k_p == pytest.approx(-773, rel=0.01)  # Table 3.1 (ERRATA 001-2)
    result = run_cli("design", config, "--json")
    assert result.returncode == 0, result.stderr
    import json

    profile = json.loads(result.stdout)["operating_point"]["inductance_profile"]
    assert profile["fit"]["points"] == 9
    assert profile["p2"] == pytest.approx(FIT.p2, rel=1e-6)


def test_units_as_options_and_swapped_columns(tmp_path):
    x, L = thesis_points()
    plain = write_csv(tmp_path / "plain.csv", x, L, header=None)
    result = run_cli("fit-inductance", plain, "--gap-unit", "mm", "--inductance-unit", "mH")
    assert result.returncode == 0, result.stderr
    swapped = tmp_path / "swapped.csv"
    swapped.write_text("L (uH), gap (m)\n" + "".join(f"{b * 1e3:.9g}, {a * 1e-3:.9g}\n" for a, b in zip(x, L)),
                       encoding="utf-8")
    pts = read_points(swapped.read_text(encoding="utf-8"), file="swapped.csv")
    np.testing.assert_allclose(pts.gap, x * 1e-3)
    np.testing.assert_allclose(pts.inductance, L * 1e-3, rtol=1e-8)


BAD = [
    # (id, csv text, options, words in the message)
    ("no-units", "0.001, 0.05\n0.002, 0.04\n0.003, 0.035\n", [], ["no gap unit", "--gap-unit"]),
    ("too-few-points", "gap [mm], L [mH]\n1, 50\n2, 40\n", [], ["3 parameters", "got 2"]),
    ("non-monotonic", "gap [mm], L [mH]\n1, 50\n2, 40\n3, 45\n4, 30\n", [], ["non-monotonic"]),
    ("not-a-number", "gap [mm], L [mH]\n1, 50\n2, forty\n3, 35\n", [], ["line 3", "'forty'"]),
    ("wrong-dimension", "gap [mm], L [mF]\n1, 50\n2, 40\n3, 35\n", [],
     ["inductance unit 'mF' is a capacitance, expected an inductance, e.g. '389 uH'"]),
    ("three-columns", "gap [mm], L [mH], T [C]\n1, 50, 20\n", [], ["exactly two columns"]),
    # L falls through its pole at x = -q1 = -0.84 mm: not positive over a range reaching -1 mm.
    ("non-positive-over-range", None, ["--gap-range", "-1,12"], ["pole", "gap range"]),
    ("empty", "# nothing\n", [], ["no data rows"]),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_data_is_refused_clearly_without_output(tmp_path, case):
    _, text, options, words = case
    data = tmp_path / "bad.csv"
    if text is None:
        write_csv(data, *thesis_points())
    else:
        data.write_text(text, encoding="utf-8")
    out = tmp_path / "out.toml"
    result = run_cli("fit-inductance", data, "-o", out, *options)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and result.stdout == ""
    message = result.stderr.strip()
    assert message.startswith(f"error: {data}"), message
    for word in words:
        assert word in message, message
    assert not out.exists() and not list(tmp_path.glob(".out.toml.*"))


def test_never_overwrites_a_foreign_file(tmp_path):
    data = write_csv(tmp_path / "L.csv", *thesis_points())
    config = tmp_path / "actuator.toml"
    config.write_text((CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8"), encoding="utf-8")
    before = config.read_bytes()
    result = run_cli("fit-inductance", data, "-o", config)
    assert result.returncode == 2 and "refusing to overwrite" in result.stderr
    assert config.read_bytes() == before


def test_read_points_errors_are_config_errors():
    with pytest.raises(ConfigError, match="inductance unit"):
        read_points("gap [mm], L\n1, 2\n", file="x.csv")


def test_json_is_one_object_with_the_design_json_profile_keys(tmp_path):
    import json

    data = write_csv(tmp_path / "L.csv", *thesis_points())
    out = tmp_path / "inductance.toml"
    result = run_cli("fit-inductance", data, "--json", "-o", out)
    assert result.returncode == 0, result.stderr
    d = json.loads(result.stdout)  # stdout is the JSON object alone; "wrote" goes to stderr
    assert result.stderr == f"wrote {out}\n"
    profile = d["inductance_profile"]
    np.testing.assert_allclose([profile["p1"], profile["p2"], profile["q1"]], [FIT.p1, FIT.p2, FIT.q1], rtol=1e-6)
    assert set(profile["fit"]) == {"points", "rms_residual", "max_residual", "gauss_newton_steps"}
    assert profile["fit"]["points"] == 13 == len(d["rows"])
    assert d["gap_range"] == pytest.approx([0.0, 12e-3])  # SI, as design --json
    assert d["units_read"] == {"gap": "mm", "inductance": "mH"}
    row = d["rows"][8]  # 8 mm: L = 24.1 mH (thesis Sec. 4.1.7), in H
    assert row["gap"] == pytest.approx(8e-3) and row["inductance"] == pytest.approx(24.1e-3, rel=0.01)
    assert row["residual"] == pytest.approx(row["fit"] - row["inductance"]) and abs(row["residual"]) < 1e-9
    assert row["inverse_gap"] == pytest.approx(8e-3, rel=1e-6)
    # the section --output wrote is the one in the JSON
    assert d["section"] == tomllib.loads(out.read_text(encoding="utf-8"))
    # design --json of a config with points reports the same profile keys
    design_keys = {"p1", "p2", "q1", "fit"}
    assert design_keys <= set(profile)


def test_json_bad_input_is_one_message_and_no_json(tmp_path):
    data = write_csv(tmp_path / "L.csv", [1, 2], [30, 25])
    result = run_cli("fit-inductance", data, "--json")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith(f"error: {data}: ")
