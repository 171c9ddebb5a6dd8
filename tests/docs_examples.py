"""The examples of the documentation (docs/*.md, README.md), read out of their fenced blocks and
run as written, so the pages stay true (tests/test_docs.py, tests/test_readme.py).

What a page marks up, and how it is run:

- A ```` ```sh ```` block: every line that starts with ``levtune `` (after optional ``NAME=value``
  environment assignments) is a command, run in order from the top of the page; a final
  ``> FILE`` writes its stdout to FILE. A shell comment
  after it may carry tags, separated by ``;``: ``# exits 1`` (the exit code the example has; 0
  otherwise) and ``# slow`` (the example, and the page's run with it, goes under ``-m slow``).
  Other lines (``pip install``, ``dask worker``) are not run, and the test says so.
- A ```` ```console ```` block: the lines that start with ``$ `` are commands as above; the lines
  below one, up to the next command, are output it must print (stdout, then stderr), line for
  line and in order, each compared without its trailing blanks; a line ``...`` stands for any
  lines left out.
- ``<!-- docs-test: run -->`` on the line before a ```` ```python ```` block: the block is executed.
- ``<!-- docs-test: file NAME -->`` on the line before a block: its text is written to NAME, for
  the commands below it; ``<!-- docs-test: append NAME -->``: its text is added to the end of NAME
  (a section added to a bundled config, say).
- A command that names the cluster address ``tcp://HOST:8786`` runs in the slow run, on a local
  dask.distributed cluster whose address replaces it.

A page runs in a fresh working directory holding a copy of ``configs/`` and ``examples/``, so every command reads
the bundled configs by the paths the page prints and every file it writes lands there.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from conftest import ROOT, run_cli

CLUSTER = "tcp://HOST:8786"
"""The scheduler address the pages write; a test cluster's address replaces it."""

COLUMNS = "80"
"""The terminal width the examples' output is shown at (rich's width when not on a terminal)."""

_FENCE = re.compile(r"^```(?P<lang>[\w-]*)[^\n]*\n(?P<body>.*?)^```[ \t]*$", re.M | re.S)
_MARK = re.compile(r"<!-- docs-test: (?P<what>run|(?P<mode>file|append) (?P<name>[^\s>]+)) -->")
_SHELLS = {"sh", "console"}
_ENV = re.compile(r"^[A-Z_][A-Z0-9_]*=")


@dataclass(frozen=True)
class Example:
    """One runnable piece of a page, where it is (``page:line``) and what it expects."""

    where: str
    kind: str  # "command", "python", "file", "append" or "skip" (shown, not run: ``reason`` says why)
    text: str  # the command line as written, the code, or the file's text
    argv: tuple[str, ...] = ()
    env: tuple[tuple[str, str], ...] = ()
    exit_code: int = 0
    slow: bool = False
    output: tuple[str, ...] = ()
    name: str = ""  # the file a block writes or appends to, or a command's `> FILE`
    reason: str = ""

    @property
    def needs_cluster(self) -> bool:
        return any(CLUSTER in a for a in self.argv) or any(CLUSTER in v for _, v in self.env)


def _split_comment(line: str) -> tuple[str, str]:
    """(command, comment) of a shell line: the comment starts at the first ``#`` outside quotes
    that begins a word."""
    for i, char in enumerate(line):
        if char == "#" and (i == 0 or line[i - 1].isspace()):
            try:
                shlex.split(line[:i])
            except ValueError:  # inside quotes
                continue
            return line[:i].rstrip(), line[i + 1:].strip()
    return line.rstrip(), ""


def _command(where: str, line: str, output: tuple[str, ...] = ()) -> Example:
    command, comment = _split_comment(line)
    tags = [t.strip() for t in comment.split(";")]
    exits = [int(m.group(1)) for t in tags if (m := re.match(r"exits (\d+)\b", t))]
    slow = any(re.match(r"slow\b", t) for t in tags)
    words = shlex.split(command)
    env = []
    while words and _ENV.match(words[0]):
        name, _, value = words.pop(0).partition("=")
        env.append((name, value))
    if not words or words[0] != "levtune":
        return Example(where, "skip", command, reason="not a levtune command")
    if any(w in ("|", "&&", "||", ";", "<", "2>") for w in words):
        return Example(where, "skip", command, reason="a shell pipeline; only `> FILE` is understood")
    stdout = ""
    if len(words) > 2 and words[-2] == ">":
        stdout, words = words[-1], words[:-2]
    return Example(where, "command", command, argv=tuple(words[1:]), env=tuple(env),
                   exit_code=exits[0] if exits else 0, slow=slow, output=output, name=stdout)


def examples(path: Path) -> list[Example]:
    """The examples of the Markdown file ``path``, in page order."""
    text = path.read_text(encoding="utf-8")
    found: list[Example] = []
    for block in _FENCE.finditer(text):
        first = text.count("\n", 0, block.start("body")) + 1  # line number of the block's first line
        before = text[:block.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = _MARK.fullmatch(before.strip())
        lang, body = block.group("lang"), block.group("body")
        lines = body.splitlines()
        if mark and mark.group("name"):
            found.append(Example(f"{path.name}:{first}", mark.group("mode"), body, name=mark.group("name")))
        elif lang == "python":
            if mark:
                found.append(Example(f"{path.name}:{first}", "python", body))
        elif lang == "sh":
            for n, line in enumerate(lines):
                if line.strip() and not line.lstrip().startswith("#"):
                    found.append(_command(f"{path.name}:{first + n}", line.strip()))
        elif lang == "console":
            starts = [n for n, line in enumerate(lines) if line.startswith("$ ")]
            for k, n in enumerate(starts):
                end = starts[k + 1] if k + 1 < len(starts) else len(lines)
                shown = tuple(line.rstrip() for line in lines[n + 1:end])
                found.append(_command(f"{path.name}:{first + n}", lines[n][2:].strip(), shown))
    return found


def working_copy(directory: Path) -> Path:
    """``directory`` with a copy of the bundled configs, as the pages' commands expect."""
    shutil.copytree(ROOT / "configs", directory / "configs")
    shutil.copytree(ROOT / "examples", directory / "examples")
    return directory


@contextlib.contextmanager
def _environment(changes: dict[str, str]):
    saved = {name: os.environ.get(name) for name in changes}
    os.environ.update(changes)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _subsequence(shown: tuple[str, ...], printed: list[str]) -> str | None:
    """None when the ``shown`` lines occur in ``printed`` in order (``...`` skips), else the first
    shown line that does not."""
    at = 0
    for line in shown:
        if line == "...":
            continue
        try:
            at = printed.index(line, at) + 1
        except ValueError:
            return line
    return None


def run(example: Example, cwd: Path, cluster: str | None = None) -> None:
    """Run one example in ``cwd`` and assert what it expects; ``cluster`` replaces CLUSTER."""
    if example.kind == "file":
        (cwd / example.name).parent.mkdir(parents=True, exist_ok=True)
        (cwd / example.name).write_text(example.text, encoding="utf-8")
    elif example.kind == "append":
        with (cwd / example.name).open("a", encoding="utf-8") as file:
            file.write("\n" + example.text)
    elif example.kind == "python":
        with contextlib.chdir(cwd):
            exec(compile(example.text, example.where, "exec"), {"__name__": "__docs__"})
    elif example.kind == "command":
        def address(value: str) -> str:
            return value.replace(CLUSTER, cluster) if cluster else value

        env = {"COLUMNS": COLUMNS, **{name: address(value) for name, value in example.env}}
        with _environment(env):
            result = run_cli(*map(address, example.argv), cwd=cwd)
        if example.name:
            (cwd / example.name).write_text(result.stdout, encoding="utf-8")
        printed = [line.rstrip() for line in (result.stdout + result.stderr).splitlines()]
        assert result.returncode == example.exit_code, (
            f"{example.where}: `{example.text}` exited {result.returncode}, the page says "
            f"{example.exit_code} (tag it `# exits N` if that is its code)\n{result.stdout}\n{result.stderr}")
        missing = _subsequence(example.output, printed)
        assert missing is None, (
            f"{example.where}: `{example.text}` no longer prints the line\n{missing!r}\n(in that order "
            f"after the lines above it); paste what it prints now:\n" + "\n".join(printed))


@dataclass
class Report:
    """What a page's run left out, and why (printed by the tests)."""

    not_run: list[str] = field(default_factory=list)

    def note(self, example: Example, reason: str) -> None:
        self.not_run.append(f"{example.where}: not run ({reason}): {example.text.splitlines()[0]}")


def run_page(path: Path, cwd: Path, slow: bool, cluster: str | None = None) -> Report:
    """Run the examples of ``path`` in order in ``cwd``: with ``slow`` false those not tagged slow
    (and needing no cluster), with ``slow`` true all of them (those needing a cluster on
    ``cluster``, or left out with the reason when it is None)."""
    report = Report()
    for example in examples(path):
        if example.kind == "skip":
            report.note(example, example.reason)
        elif example.needs_cluster and not (slow and cluster):
            report.note(example, "needs a dask.distributed cluster: runs with -m slow"
                        if not slow else "dask.distributed is not installed")
        elif example.slow and not slow:
            report.note(example, "tagged slow: runs with -m slow")
        else:
            run(example, cwd, cluster)
    return report
