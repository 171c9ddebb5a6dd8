"""The README stays true: its quick start is two commands on the bundled config, the excerpt it
shows is what the first prints now, and its table of commands names every command once, each
with a link to its page in docs/."""

from __future__ import annotations

import re
import unicodedata

from conftest import DOCS, ROOT
from docs_examples import examples, run_page, working_copy

README_PATH = ROOT / "README.md"
README = README_PATH.read_text(encoding="utf-8")


def test_quick_start_is_two_commands_with_the_bundled_config():
    block = re.search(r"## Quick start.*?```sh\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert block == ["pip install . && levtune design configs/rickwaertz2021.toml",
                     'pip install ".[test]" && python -m pytest -q']
    assert (ROOT / "configs" / "rickwaertz2021.toml").exists()


def test_quick_start_output_is_what_design_prints(tmp_path):
    # The console excerpt, line for line (80 columns: every figure is deterministic to the
    # digits shown); the sh block's lines are pip commands, not run here.
    shown = [e for e in examples(README_PATH) if e.kind == "command"]
    assert [e.text for e in shown] == ["levtune design configs/rickwaertz2021.toml"]
    assert len([line for line in shown[0].output if line != "..."]) >= 10
    report = run_page(README_PATH, working_copy(tmp_path), slow=False)
    for line in report.not_run:
        print(line)


def slugify(title: str) -> str:
    """A heading's anchor as mkdocs (Python-Markdown's toc) makes it; GitHub's agrees for these."""
    ascii_title = unicodedata.normalize("NFKD", title).encode("ascii", "ignore").decode("ascii")
    return re.sub(r"[-\s]+", "-", re.sub(r"[^\w\s-]", "", ascii_title).strip().lower())


def _anchors(page) -> set[str]:
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.M | re.S)
    return {slugify(re.sub(r"[`*]", "", title)) for title in re.findall(r"^#+ (.+)$", text, re.M)}


def test_commands_table_has_every_command_once_with_its_page():
    from levtune import cli

    rows = re.findall(r"^\| \[`levtune ([\w-]+)[^`]*`\]\(docs/([\w-]+\.md)(?:#([\w-]+))?\) \| [^|]+ \|$", README, re.M)
    commands = [cli._name(info) for info in cli.app.registered_commands]
    assert sorted(name for name, _, _ in rows) == sorted(commands)
    for name, page, anchor in rows:
        assert (DOCS / page).exists(), (name, page)
        assert not anchor or anchor in _anchors(DOCS / page), (name, page, anchor)


def test_links_into_docs_exist():
    links = re.findall(r"\]\((docs/[^)#\s]+)(?:#([^)\s]+))?\)", README)
    assert len(links) > 10
    for path, anchor in links:
        assert (ROOT / path).exists(), path
        assert not anchor or anchor in _anchors(ROOT / path), (path, anchor)
