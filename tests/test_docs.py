"""The documentation site stays true: it builds with mkdocs without a warning, every page of docs/
is in its nav, its config reference is the schema's, and every example in it runs as written
and prints what the page shows (tests/docs_examples.py says how a page marks them up).

The default run runs every example that is not tagged ``# slow``; ``-m slow`` runs each page
that has slow ones whole, in order, on a local dask.distributed cluster where a page needs one.
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from conftest import CONFIGS, DOCS, ROOT, docs_page
from docs_examples import examples, run_page, working_copy
from numeric import assert_same_roots

from levtune.config import reference_markdown

PAGES = sorted(DOCS.glob("*.md"))
SLOW_PAGES = [page for page in PAGES if any(e.slow or e.needs_cluster for e in examples(page))]


def test_the_site_builds_without_a_warning(tmp_path):
    pytest.importorskip("mkdocs", reason="mkdocs is not installed (pip install '.[test]')")
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                             str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "WARNING" not in result.stderr, result.stderr
    assert {p.stem for p in PAGES} <= {p.name for p in (tmp_path / "site").iterdir()} | {"index"}


def test_every_page_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    listed = re.findall(r"^\s*- [^:\n]+: (\S+\.md)\s*$", nav, re.M)
    missing = [page.name for page in PAGES if page.name not in listed]
    assert not missing, f"add a line for each to the nav of mkdocs.yml: {missing}"
    assert not [name for name in listed if not (DOCS / name).exists()]


def test_every_page_has_one_title():
    for page in PAGES:
        text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.M | re.S)
        titles = re.findall(r"^# ", text, re.M)
        assert len(titles) == 1, f"{page.name}: {len(titles)} top-level headings"


def _python_api_prints(out: str) -> None:
    """What the Python API page's example prints is what its comments say."""
    lines = out.splitlines()
    k_pid, pm = map(float, lines[0].split())
    assert round(k_pid, 1) == -11532.6 and round(pm, 1) == 21.1
    lower, upper, delay = map(float, lines[1].split())
    assert lower > 6 and upper > 6 and 1e-3 < delay < 3e-3
    # control.dcgain(T): the zero-current loop takes gap and current back (deviations 0)
    dc = [float(v) for v in re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", " ".join(lines[2:]))]
    assert len(dc) == 3 and max(abs(v) for v in dc) < 1e-9


PRINTS = {"python-api.md": _python_api_prints}
"""Checks of what a page's python examples print, beyond running without an error."""


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_page_examples_run_as_written(page, tmp_path, capsys):
    report = run_page(page, working_copy(tmp_path), slow=False)
    if page.name in PRINTS:
        PRINTS[page.name](capsys.readouterr().out)
    for line in report.not_run:
        print(line)


def test_the_python_api_example_is_run():
    assert [e.kind for e in examples(DOCS / "python-api.md")] == ["python"]


@pytest.fixture(scope="module")
def cluster_address():
    """A local dask.distributed cluster (two single-threaded workers) for the pages' cluster
    examples, or None when dask.distributed is not installed (the examples then say so)."""
    try:
        import distributed
    except ImportError:
        yield None
        return
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as local:
        yield local.scheduler_address


@pytest.mark.slow
@pytest.mark.parametrize("page", SLOW_PAGES, ids=lambda p: p.name)
def test_page_examples_run_as_written_with_the_slow_ones(page, tmp_path, request):
    cluster = request.getfixturevalue("cluster_address") if any(e.needs_cluster for e in examples(page)) else None
    report = run_page(page, working_copy(tmp_path), slow=True, cluster=cluster)
    for line in report.not_run:
        print(line)


def test_the_examples_are_found():
    """The markup the pages use is the markup the runner reads: every kind occurs, and no command
    hides where it would not run (an indented block, a fence other than sh, console, or text for
    a synopsis)."""
    kinds = {e.kind for page in PAGES for e in examples(page)}
    assert {"command", "python", "file", "append", "skip"} <= kinds, kinds
    assert any(e.exit_code for page in PAGES for e in examples(page))
    assert any(e.output for page in PAGES for e in examples(page))
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for block in re.finditer(r"^```([\w-]*)[^\n]*\n(.*?)^```", text, re.M | re.S):
            if block.group(1) not in ("sh", "console", "text"):
                assert not re.search(r"^(\$ )?levtune ", block.group(2), re.M), \
                    f"{page.name}: a levtune command in a ```{block.group(1)} block: use sh or console"
        outside = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
        assert not re.search(r"^ {4,}(\$ )?levtune ", outside, re.M), f"{page.name}: an indented command block"


def test_config_reference_matches_the_schema():
    section = re.search(r"<!-- config-reference:start -->\n(.*?)<!-- config-reference:end -->",
                        docs_page("config-reference.md"), re.S)
    assert section, "docs/config-reference.md lost its config-reference markers"
    assert section.group(1) == reference_markdown(), "run `levtune schema --markdown` and paste it between the markers"


def test_api_objects_are_the_analysed_loop():
    import control

    import levtune

    for path in sorted(CONFIGS.glob("*.toml")):
        d = levtune.design(path.read_text(encoding="utf-8"))
        figures = levtune.analyse(levtune.loop_gain(d))
        assert figures.phase_margin_deg == d.closed_loop.phase_margin_deg
        assert figures.gain_margin_upper_db == d.closed_loop.gain_margin_upper_db
        T = levtune.closed_loop(d)
        assert T.dt == d.closed_loop.dt and list(T.output_labels)[:2] == ["gap", "current"]
        assert_same_roots(control.poles(T), d.closed_loop.poles_z, atol=1e-9)
        cont = levtune.analyse(levtune.loop_gain(d, "continuous"))
        assert cont.phase_margin_deg == d.closed_loop_continuous.phase_margin_deg
