"""The README stays true: its config reference is the schema's, its quick start commands exist."""

from __future__ import annotations

import re

from conftest import ROOT
from levtune.config import reference_markdown

README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_config_reference_matches_the_schema():
    section = re.search(r"<!-- config-reference:start -->\n(.*?)<!-- config-reference:end -->", README, re.S)
    assert section, "README lost its config-reference markers"
    assert section.group(1) == reference_markdown(), "run `levtune schema --markdown` and paste it"


def test_quick_start_is_two_commands_with_the_bundled_config():
    block = re.search(r"## Quick start.*?```sh\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert block == ["pip install . && levtune design configs/rickwaertz2021.toml",
                     'pip install ".[test]" && python -m pytest -q']
    assert (ROOT / "configs" / "rickwaertz2021.toml").exists()
