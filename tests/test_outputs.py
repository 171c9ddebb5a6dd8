"""Output files: a bad output path
is one message naming the option or config key and what would be valid, exit 2, no traceback
and no file left behind; a run writes all of its outputs or none; bad CSV input is a message
naming the file and line; large fit-inductance inputs are summarised."""

from __future__ import annotations

import errno
import os
import shutil
import string
import tempfile
from pathlib import Path

import pytest
import slow
import tomli_w
from conftest import PAPER_CONFIG, paper_config_data, run_cli
from hypothesis import strategies as st

from levtune import files
from levtune.errors import ConfigError

LONG = "a" * 300


def listing(root: Path) -> list[str]:
    """Every file and folder under ``root`` (hidden temporary files included)."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def assert_refused(result, before: list[str], root: Path, *named: str) -> str:
    """The contract: exit 2, exactly one "error:" line naming ``named``, no traceback, and the
    folder exactly as before. Returns the error line."""
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr + result.stdout
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr
    for text in named:
        assert text in errors[0], errors[0]
    assert listing(root) == before
    return errors[0]


def write_inputs(root: Path) -> None:
    """The input files the commands below read: a trace CSV and measured inductance points."""
    (root / "in.csv").write_text("gap_ref,gap_meas\n0.001,0.0011\n0.001,0.00105\n", encoding="utf-8")
    rows = [f"{x:.3f},{(0.0151 * x * 1e-3 + 9.267e-5) / (x * 1e-3 + 0.0008391) * 1e3:.9f}"
            for x in (0.5 * k for k in range(1, 25))]
    (root / "L.csv").write_text("gap [mm], inductance [mH]\n" + "\n".join(rows) + "\n", encoding="utf-8")


def write_config(root: Path, name: str = "actuator.toml", **export) -> Path:
    """The paper config with an [export] section, written to ``root/name``."""
    data = paper_config_data()
    data["export"] = {**data.get("export", {}), **export}
    path = root / name
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
# Every command, every output option, every kind of bad path

COMMANDS = {  # (command, option as reported): argv with the output path P
    ("design", "--output"): lambda p: ["design", PAPER_CONFIG, "-o", p],
    ("design", "--plot"): lambda p: ["design", PAPER_CONFIG, "--plot", p],
    ("sweep-kc", "--csv"): lambda p: ["sweep-kc", PAPER_CONFIG, "--points", "3", "--csv", p],
    ("sweep-kc", "--plot"): lambda p: ["sweep-kc", PAPER_CONFIG, "--points", "3", "--plot", p],
    ("trace", "--output"): lambda p: ["trace", PAPER_CONFIG, "--loop", "gap", "-i", "in.csv", "-o", p],
    ("check", "--output"): lambda p: ["check", PAPER_CONFIG, "--output", p],
    ("check", "--output json"): lambda p: ["check", PAPER_CONFIG, "--format", "json", "-o", p],
    ("export-header", "--output"): lambda p: ["export-header", PAPER_CONFIG, "-o", p],
    ("fit-inductance", "--output"): lambda p: ["fit-inductance", "L.csv", "-o", p],
    ("init", "PATH"): lambda p: ["init", p],
}

BAD_KINDS = {  # kind: (path with the output's suffix S, folders to create first)
    "empty": (lambda s: "", ()),
    "directory": (lambda s: f"adir{s}", ("adir{s}",)),
    "trailing slash": (lambda s: f"new{s}/", ()),
    "missing parent": (lambda s: f"nodir/out{s}", ()),
    "too long": (lambda s: f"{LONG}{s}", ()),
    "dot": (lambda s: ".", ()),
    "file as folder": (lambda s: f"in.csv/out{s}", ()),
}


@pytest.mark.parametrize("kind", BAD_KINDS)
@pytest.mark.parametrize("command, option", COMMANDS)
def test_every_bad_output_path_is_refused_before_anything_is_written(command, option, kind, tmp_path):
    write_inputs(tmp_path)
    suffix = ".png" if option == "--plot" else ".out"
    make_path, folders = BAD_KINDS[kind]
    for folder in folders:
        (tmp_path / folder.format(s=suffix)).mkdir()
    before = listing(tmp_path)
    result = run_cli(*COMMANDS[command, option](make_path(suffix)), cwd=tmp_path)
    assert_refused(result, before, tmp_path, option.split()[0])


@pytest.mark.parametrize("command, option", [key for key in COMMANDS if key[0] != "init"])
def test_a_good_output_path_is_written(command, option, tmp_path):
    write_inputs(tmp_path)
    name = "out.png" if option == "--plot" else "out.txt"
    result = run_cli(*COMMANDS[command, option](name), cwd=tmp_path)
    assert result.returncode in (0, 1), result.stderr  # check: 1 = the paper config's findings
    assert (tmp_path / name).is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# ---------------------------------------------------------------------------------------------
# The reproducers of the issue, one each


def test_design_output_empty(tmp_path):
    before = listing(tmp_path)
    line = assert_refused(run_cli("design", PAPER_CONFIG, "-o", "", cwd=tmp_path), before, tmp_path)
    assert line == "error: --output: is empty; give a file name, e.g. design.toml"


@pytest.mark.parametrize("given", ["somedir", "somedir/"])
def test_design_output_directory(given, tmp_path):
    (tmp_path / "somedir").mkdir()
    before = listing(tmp_path)
    line = assert_refused(run_cli("design", PAPER_CONFIG, "-o", given, cwd=tmp_path), before, tmp_path,
                          "--output", "somedir/design.toml")
    assert ("is a directory" if given == "somedir" else "ends in '/'") in line


def test_design_output_name_too_long(tmp_path):
    before = listing(tmp_path)
    line = assert_refused(run_cli("design", PAPER_CONFIG, "-o", LONG + ".toml", cwd=tmp_path), before,
                          tmp_path, "--output", "305 bytes", "at most 255")
    assert len(line) < 300  # the name is abbreviated


def test_trace_output_directory(tmp_path):
    write_inputs(tmp_path)
    (tmp_path / "somedir").mkdir()
    before = listing(tmp_path)
    assert_refused(run_cli("trace", PAPER_CONFIG, "--loop", "gap", "-i", "in.csv", "-o", "somedir/",
                           cwd=tmp_path), before, tmp_path, "--output", "somedir/trace.csv")


def test_trace_output_dash_is_stdout(tmp_path):
    write_inputs(tmp_path)
    result = run_cli("trace", PAPER_CONFIG, "--loop", "gap", "-i", "in.csv", "-o", "-", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("gap_ref,gap_meas,")
    assert not (tmp_path / "-").exists()


def test_sweep_csv_directory(tmp_path):
    (tmp_path / "somedir").mkdir()
    before = listing(tmp_path)
    assert_refused(run_cli("sweep-kc", PAPER_CONFIG, "--csv", "somedir", cwd=tmp_path), before, tmp_path,
                   "--csv", "is a directory", "somedir/sweep.csv")


def test_check_output_directory(tmp_path):
    (tmp_path / "somedir").mkdir()
    before = listing(tmp_path)
    assert_refused(run_cli("check", PAPER_CONFIG, "--output", "somedir", cwd=tmp_path), before, tmp_path,
                   "--output", "is a directory")


@pytest.mark.parametrize("given, message", [("", "--headers is empty"),
                                            (LONG, "--headers must be an existing directory"),
                                            ("missing", "--headers must be an existing directory"),
                                            ("in.csv", "--headers must be an existing directory")])
def test_check_headers_option(given, message, tmp_path):
    write_inputs(tmp_path)
    before = listing(tmp_path)
    assert_refused(run_cli("check", PAPER_CONFIG, "--headers", given, cwd=tmp_path), before, tmp_path,
                   message)


@pytest.mark.parametrize("export_file, message", [(LONG + ".h", "302 bytes"), ("sub/", "ends in '/'"),
                                                  (".", "is a directory")])
def test_check_headers_derived_name(export_file, message, tmp_path):
    # The header name comes from [export] file: a name export-header refuses is a config error
    # of that key in the report (exit 2), never an OSError.
    config = write_config(tmp_path, file=export_file)
    (tmp_path / "headers").mkdir()
    before = listing(tmp_path)
    result = run_cli("check", config, "--headers", "headers", cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr + result.stdout
    assert "export.file" in result.stdout and message in result.stdout, result.stdout
    assert listing(tmp_path) == before


@pytest.mark.parametrize("export_file, message", [(LONG + ".h", "302 bytes"), ("sub/", "ends in '/'"),
                                                  ("adir", "is a directory"),
                                                  ("nodir/x.h", "does not exist")])
def test_export_header_config_file_key(export_file, message, tmp_path):
    config = write_config(tmp_path, file=export_file)
    (tmp_path / "adir").mkdir()
    before = listing(tmp_path)
    line = assert_refused(run_cli("export-header", config, cwd=tmp_path), before, tmp_path,
                          "export.file", message)
    assert line.startswith(f"error: {config}: export.file: ")


def test_export_header_dash_is_stdout(tmp_path):
    result = run_cli("export-header", PAPER_CONFIG, "-o", "-", cwd=tmp_path)
    assert result.returncode == 0 and result.stdout.startswith("/*")
    assert listing(tmp_path) == []


def test_fit_inductance_output_directory(tmp_path):
    write_inputs(tmp_path)
    (tmp_path / "somedir").mkdir()
    before = listing(tmp_path)
    assert_refused(run_cli("fit-inductance", "L.csv", "-o", "somedir", cwd=tmp_path), before, tmp_path,
                   "--output", "is a directory")


# ---------------------------------------------------------------------------------------------
# All outputs of a run or none


def test_design_output_and_bad_plot_leave_nothing(tmp_path):
    before = listing(tmp_path)
    assert_refused(run_cli("design", PAPER_CONFIG, "--output", "out.toml", "--plot", "nodir/p.png",
                           cwd=tmp_path), before, tmp_path, "--plot", "nodir")


def test_sweep_csv_and_bad_plot_leave_nothing(tmp_path):
    before = listing(tmp_path)
    assert_refused(run_cli("sweep-kc", PAPER_CONFIG, "--csv", "out.csv", "--plot", "nodir/p.png",
                           cwd=tmp_path), before, tmp_path, "--plot", "nodir")


def test_two_outputs_may_not_be_one_file(tmp_path):
    before = listing(tmp_path)
    assert_refused(run_cli("design", PAPER_CONFIG, "-o", "x.png", "--plot", "./x.png", cwd=tmp_path),
                   before, tmp_path, "--plot", "same file as --output")


@pytest.mark.parametrize("existing", [False, True])
def test_a_plot_failing_while_written_leaves_no_toml(existing, tmp_path, monkeypatch):
    # The paths are fine; the disk fills while the plot is saved: the TOML file of the same run
    # is not left behind, and a TOML file that existed keeps its old content.
    import matplotlib.figure

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    if existing:
        (tmp_path / "out.toml").write_text("old\n", encoding="utf-8")
    before = listing(tmp_path)
    assert_refused(run_cli("design", PAPER_CONFIG, "-o", "out.toml", "--plot", "p.png", cwd=tmp_path),
                   before, tmp_path, "p.png", "No space left on device")
    if existing:
        assert (tmp_path / "out.toml").read_text(encoding="utf-8") == "old\n"


def test_a_failed_rename_removes_the_new_files_of_the_run(tmp_path):
    (tmp_path / "old.txt").write_text("old\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="b.txt: cannot write the file"):
        with files.all_or_none():
            files.write_atomic(tmp_path / "a.txt", "a\n")
            files.write_atomic(tmp_path / "old.txt", "new\n")
            files.write_atomic(tmp_path / "b.txt", "b\n")
            (tmp_path / "b.txt").mkdir()  # the last rename fails
    # a.txt was new: removed; old.txt was replaced before the failure (nothing is restored)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt", "old.txt"]
    assert (tmp_path / "old.txt").read_text(encoding="utf-8") == "new\n"


def test_outputs_of_a_run_appear_only_at_its_end(tmp_path):
    with files.all_or_none():
        files.write_atomic(tmp_path / "a.txt", "a\n")
        assert not (tmp_path / "a.txt").exists()
    assert (tmp_path / "a.txt").read_text(encoding="utf-8") == "a\n"
    with pytest.raises(RuntimeError):
        with files.all_or_none():
            files.write_atomic(tmp_path / "b.txt", "b\n")
            raise RuntimeError
    assert listing(tmp_path) == ["a.txt"]


# ---------------------------------------------------------------------------------------------
# check_output_path itself


@pytest.mark.parametrize("given, message", [
    ("", "is empty"), ("a\0b", "NUL"), ("x/", "ends in '/'"), (".", "is a directory"),
    ("..", "is a directory"), ("d", "is a directory"), ("d/.", "is a directory"),
    ("nodir/x", "does not exist"), ("f/x", "is not in a folder"), (LONG, "300 bytes"),
    ("fifo", "not a regular file"),
])
def test_check_output_path_refusals(given, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("", encoding="utf-8")
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(ConfigError, match=message) as caught:
        files.check_output_path(given, "--out")
    assert caught.value.key == "--out"


def test_check_output_path_accepts(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "f").write_text("", encoding="utf-8")
    assert files.check_output_path("f", "--out") == Path("f")  # an existing file is replaced
    assert files.check_output_path("new", "--out") == Path("new")
    assert files.check_output_path("-", "--out", stdout=True) == Path("-")
    name = "b" * 255  # the longest name: its temporary file's name is shortened to fit
    files.write_atomic(files.check_output_path(name, "--out"), "x")
    assert (tmp_path / name).read_text(encoding="utf-8") == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["f", name])


# ---------------------------------------------------------------------------------------------
# CSV input


BIG_CELL = "9" * (200 * 1024)


def test_trace_csv_cell_over_the_field_limit(tmp_path):
    (tmp_path / "in.csv").write_text(f"gap_ref,gap_meas\n0.001,0.001\n0.001,{BIG_CELL}\n", encoding="utf-8")
    before = listing(tmp_path)
    line = assert_refused(run_cli("trace", PAPER_CONFIG, "--loop", "gap", "-i", "in.csv", "-o", "out.csv",
                                  cwd=tmp_path), before, tmp_path, "in.csv", "line 3")
    assert "longer than 131072 characters" in line


def test_fit_inductance_csv_cell_over_the_field_limit(tmp_path):
    (tmp_path / "L.csv").write_text(f"gap [mm], inductance [mH]\n1,{BIG_CELL}\n", encoding="utf-8")
    before = listing(tmp_path)
    assert_refused(run_cli("fit-inductance", "L.csv", "-o", "out.toml", cwd=tmp_path), before, tmp_path,
                   "L.csv", "line 2", "longer than 131072 characters")


def test_fit_inductance_summarises_many_points(tmp_path):
    n = 500
    rows = [f"{x:.6f},{(0.0151 * x * 1e-3 + 9.267e-5) / (x * 1e-3 + 0.0008391) * 1e3:.9f}"
            for x in (0.5 + 11.5 * k / (n - 1) for k in range(n))]
    (tmp_path / "L.csv").write_text("gap [mm], inductance [mH]\n" + "\n".join(rows) + "\n", encoding="utf-8")
    result = run_cli("fit-inductance", "L.csv", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"{n - 20} more points" in result.stdout
    assert "the 10 smallest and 10 largest gaps of 500" in result.stdout
    assert result.stdout.count(" µm │") + result.stdout.count(" mm │") < 60  # not one row per point


# ---------------------------------------------------------------------------------------------
# Any path string


SEGMENT = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
PATHS = st.one_of(
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40),
    st.lists(st.one_of(SEGMENT, st.sampled_from([".", "", "sub", "out.toml", "a" * 256])),
             min_size=1, max_size=4).map("/".join),
    st.text(alphabet=string.ascii_letters + "./-_ ", min_size=200, max_size=300),
).filter(lambda p: not os.path.isabs(p) and ".." not in p.split("/"))


@pytest.mark.parametrize("examples", slow.examples(10, 40))
def test_design_output_any_path(examples, tmp_path):
    slow.run_examples(_design_output_any_path, examples, {"path": PATHS}, fixed={"tmp_path": tmp_path})


def _design_output_any_path(path, tmp_path):
    # Confined to a fresh folder under tmp_path (no absolute paths, no '..'): exit 0 with the
    # file written there, or exit 2 with nothing written, never a traceback.
    root = Path(tempfile.mkdtemp(dir=tmp_path))
    (root / "sub").mkdir()
    before = listing(root)
    try:
        result = run_cli("design", PAPER_CONFIG, f"--output={path}", cwd=root)
        assert "Traceback" not in result.stderr + result.stdout
        if result.returncode == 0:
            written = sorted(set(listing(root)) - set(before))
            assert len(written) == 1 and (root / written[0]).is_file(), written
            assert os.path.samefile(root / written[0], root / path)
        else:
            assert result.returncode == 2, result.stderr
            assert result.stderr.startswith("error:"), result.stderr
            assert listing(root) == before
    finally:
        shutil.rmtree(root)


def test_written_files_get_the_usual_permissions(tmp_path):
    # mkstemp creates 0600 files; an output file gets what open() would give it (0666 less the
    # umask), or keeps the mode of the file it replaces
    import os
    import stat

    umask = os.umask(0o022)
    try:
        out = tmp_path / "design.toml"
        assert run_cli("design", PAPER_CONFIG, "-o", out).returncode == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o644
        out.chmod(0o600)
        assert run_cli("design", PAPER_CONFIG, "-o", out).returncode == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o600
    finally:
        os.umask(umask)


@pytest.mark.parametrize("command", [("design", "{cfg}", "-o", "{cfg}"), ("sweep-kc", "{cfg}", "--csv", "{cfg}"),
                                     ("check", "{cfg}", "--output", "{cfg}"),
                                     ("export-header", "{cfg}", "-o", "{cfg}")])
def test_an_output_is_never_the_input(tmp_path, command):
    cfg = tmp_path / "actuator.toml"
    cfg.write_bytes(PAPER_CONFIG.read_bytes())
    result = run_cli(*(a.format(cfg=cfg) for a in command))
    assert result.returncode == 2 and "is the input file this command reads" in result.stderr, result.stderr
    assert cfg.read_bytes() == PAPER_CONFIG.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["actuator.toml"]
