"""Fuzzing levtune's entry points with mutated bundled configs.

A mutation changes one value of a bundled config (or deletes it, adds an unknown key, nests it,
or damages the TOML text itself), and a command runs on the result in-process. The contract:
exit 0, or exit 2 with one "error:" line on stderr naming the file (and the key, or the count of
problems, each on a line of its own with its key after it); never a traceback or an
internal error; no output file left after a failure; and within a watchdog's time. A value that
is never valid for a number (a boolean, a decimal comma, arithmetic, a bare unit, a table...)
must be refused.

``python tests/fuzz.py --runs 5000 --seed N`` runs N mutations outside pytest and prints the
counts of each outcome, for a fuzz run that no one tuned.
"""

from __future__ import annotations

import contextlib
import random
import signal
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.toml"))
EXAMPLES = sorted(ROOT.glob("examples/*.toml"))
"""Configs beside the bundled ones that hold sections the bundled ones leave out ([excitation])."""
MUTATED = CONFIGS + EXAMPLES
WATCHDOG_S = 150
"""A bound on a hang, not a timing: the heaviest case (tune of a scheduled config, every breakpoint
and the closing check's ramps) takes about 10 s alone, several times that on a loaded 2-core
machine running the slow suite."""

NEVER_A_NUMBER = [
    True, False, "30,0 V", "3,5", "mm", "9**9**9", "2**2**2**2**2**2 kg", "1/0", "(1 s", "10**400 s",
    "", "   ", "\x00", "1 mm\x00", "1..5 mm", "1 mm 2", "'1 mm'", "1 mm)", [1, 2], {"a": 1},
    "x" * 100_000,
]
EXTREME = [0, -0.0, -1, 1, 2**63 - 1, -(2**63), 10**30, 1e308, -1e308, 5e-324, 1e-308, 1e-12, 1e40,
           0.5, 2.0, 1e3, 1e-6, 7]
UNIT_STRINGS = ["389 uH", "1.1 mm", "0.87 T", "10 kHz", "50 us", "1e-3 s", "400 mm^2", "0.5 mm/(A*s)",
                "5300 g", "-1 mm", "1e308 m", "1 kV", "3 A", "1 s", "2 ms", "1 m/s", "1 Hz"]
TEXT_DAMAGE = ["\ufeff", "[[", "= 1", "a = ", "[actuator]\n", "\x00", "x = 1\nx = 2\n", "[" * 2000,
               "a = " + "[" * 2000 + "]" * 2000, "a = " + "9" * 5000]
COMMANDS = [("design",), ("design", "--json"), ("design", "--output", "{out}/design.toml"),
            ("export-header", "--output", "{out}/x.h"), ("export-header", "--target", "stm32", "--output", "-"),
            ("check",), ("sweep-kc", "--points", "3"), ("simulate", "--step", "0.05 mm", "--duration", "0.05", "--json"),
            ("envelope", "--json"), ("tune", "--json", "--output", "{out}/tuned.toml"),
            ("trace", "--loop", "excitation", "--output", "{out}/excitation.csv"),
            ("simulate", "--excite", "--output", "{out}/measured.csv", "--json"),
            ("frf", "{measured}", "--what", "sensitivity", "--json", "--plot", "{out}/frf.png"),
            ("identify", "{measured}", "--what", "sensitivity", "--free", "k_i,k_x", "--json",
             "--output", "{out}/identified.toml"),
            ("schedule", "--json", "--no-simulate"),
            ("identify", "{log}", "--log", "--free", "k_i,k_x", "--json", "--output", "{out}/identified.toml"),
            ("simulate", "--excite", "--plant", "{config}", "--output", "{out}/measured.csv", "--json")]
EXCITE_BUDGET = {"settle_time": "0.05 s", "periods": 1, "measure_time": "0.5 s"}
"""The keys of [excitation] that ``simulate --excite`` fuzzes with when they are still at the
example's values (a short measurement: the contract, not the FRF, is under test)."""
MEASURED = "frequency_hz,magnitude_db,phase_deg,coherence\n" + "".join(
    f"{f!r},{-3.0 + 0.02 * i!r},{-1.5 * i!r},{0.5 + 0.01 * i!r}\n" for i, f in enumerate(
        (1.0, 1.5, 2.2, 3.3, 5.0, 7.5, 11.0, 16.0, 24.0, 36.0, 54.0, 80.0, 120.0, 180.0)))
"""A valid measured response (canonical CSV, 1 to 180 Hz: below every bundled loop's Nyquist
frequency) for the commands that read one, and the text ``csv_case`` mutates."""
LOG = "t,gap_ref,gap_meas,current\n" + "".join(
    f"{k * 5e-5!r},{1.15e-3 if k else 1.1e-3!r},{1.1e-3 + 5e-5 * (1 - 0.97 ** k)!r},{0.3 * k * 0.96 ** k!r}\n"
    for k in range(400))
"""A valid logged set-point step (50 us rows for 20 ms: a whole fraction of every bundled gap
loop's sample time) for ``identify --log``, and the text ``csv_case`` mutates with ``log``."""
CSV_DAMAGE = ["", "nan", "inf", "-1", "abc", "1e999", "1,2", '"', "0", "1e-320", " ", "#", "x" * 200,
              "frequency_hz", "magnitude [abs]", "phase [turns]", "re", "omega", "coherence", "2", "-0.5", "1.5",
              "1e300", "-1e300", "1e-320"]
"""What a CSV mutation writes into a cell, a header or a whole line."""
TUNE_BUDGET = "\n[tune]\npopulation = 4\ngenerations = 2\nrounds = 1\n"
"""Appended to a config that ``tune`` fuzzes (unless it has its own [tune]): the contract, not the
optimum, is under test."""


@dataclass(frozen=True)
class Case:
    config: Path
    path: tuple[str, ...]
    kind: str
    value: object
    command: tuple[str, ...]

    @property
    def must_refuse(self) -> bool:
        return self.kind == "never-a-number"


@dataclass(frozen=True)
class Outcome:
    code: int | None
    stderr: str
    problem: str  # "" when the contract holds


def leaves(data, prefix=()):
    """Every (path, value) of the TOML data's scalar and array leaves."""
    for key, value in data.items():
        if isinstance(value, dict):
            yield from leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


SCHEDULED = [c for c in MUTATED if "\n[schedule]" in c.read_text(encoding="utf-8")]
"""The configs with a [schedule]: the ones ``schedule`` fuzzes (the others it refuses for the
missing section, one line, before reading anything else)."""


def make_case(rng: random.Random, command: tuple[str, ...] | None = None) -> Case:
    config = rng.choice(SCHEDULED if command is not None and command[0] == "schedule" else MUTATED)
    data = tomllib.loads(config.read_text(encoding="utf-8"))
    items = list(leaves(data))
    path, value = rng.choice(items)
    numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
    kinds = ["delete", "extreme", "unit", "unknown-key", "text"] + (["never-a-number"] * 3 if numeric else [])
    kind = rng.choice(kinds)
    new = {"delete": None, "extreme": rng.choice(EXTREME), "unit": rng.choice(UNIT_STRINGS),
           "never-a-number": rng.choice(NEVER_A_NUMBER), "unknown-key": rng.choice(EXTREME),
           "text": rng.choice(TEXT_DAMAGE)}[kind]
    return Case(config, path, kind, new, command if command is not None else rng.choice(COMMANDS))


def config_text(case: Case) -> str:
    """The mutated config as TOML text."""
    import tomli_w

    text = case.config.read_text(encoding="utf-8")
    if case.kind == "text":
        lines = text.splitlines(keepends=True)
        where = hash(case.path) % len(lines)
        return "".join(lines[:where]) + str(case.value) + "".join(lines[where:])
    data = tomllib.loads(text)
    node = data
    for key in case.path[:-1]:
        node = node[key]
    if case.kind == "delete":
        del node[case.path[-1]]
    elif case.kind == "unknown-key":
        node[case.path[-1] + "_x"] = case.value
    else:
        node[case.path[-1]] = case.value
    return tomli_w.dumps(data)


def short_measurement(text: str, mutated: tuple[str, ...]) -> str:
    """``text`` with its [excitation] measurement shortened to EXCITE_BUDGET, every key but the
    ``mutated`` one (the text is left as it is when it does not parse)."""
    import tomli_w

    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError):  # damaged text: the command's own error
        return text
    section = data.get("excitation")
    if not isinstance(section, dict):
        return text
    for key, value in EXCITE_BUDGET.items():
        if key in section and mutated != ("excitation", key):
            section[key] = value
    try:
        return tomli_w.dumps(data)
    except (TypeError, ValueError):
        return text


class Hang(BaseException):
    """The watchdog's alarm: a BaseException, so that levtune's own handler of unexpected
    exceptions (an "internal error") does not take it for one."""


@contextlib.contextmanager
def watchdog(seconds: float):
    """Raise Hang in the main thread after ``seconds`` (a bound, not a timed assertion)."""
    def alarm(signum, frame):
        raise Hang(f"no answer after {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_case(case: Case, folder: Path) -> Outcome:
    """Run ``case`` in ``folder`` (empty) and judge it against the contract."""
    from click.testing import CliRunner

    from levtune import cli

    config = folder / "config.toml"
    out = folder / "out"
    out.mkdir()
    try:
        text = config_text(case)
    except (TypeError, ValueError) as exc:  # tomli_w cannot write it: nothing to test
        return Outcome(None, str(exc), "")
    if case.command[0] == "tune" and "[tune]" not in text:
        text += TUNE_BUDGET
    if "--excite" in case.command:
        text = short_measurement(text, case.path)
    config.write_text(text, encoding="utf-8")
    measured = folder / "measured.csv"
    measured.write_text(MEASURED, encoding="utf-8")
    log = folder / "log.csv"
    log.write_text(LOG, encoding="utf-8")
    args = [a.format(out=out, measured=measured, log=log, config=config) for a in case.command]
    argv = [args[0], str(config), *args[1:]]
    try:
        with watchdog(WATCHDOG_S), CliRunner().isolation() as (out_stream, err, _):
            code = cli.run(argv)
            sys.stdout.flush(), sys.stderr.flush()
            stdout = out_stream.getvalue().decode(errors="replace")
            stderr = err.getvalue().decode(errors="replace")
    except Hang as exc:
        return Outcome(None, str(exc), "hang")
    if "internal error:" in stderr or "Traceback" in stderr:
        return Outcome(code, stderr, "traceback")
    if code not in (0, 1, 2):
        return Outcome(code, stderr, f"exit code {code}")
    if code == 2:
        if args[0] == "check":  # a finding per problem: "FILE:LINE: KEY: error: MESSAGE" on stdout
            errors = [line for line in stdout.splitlines() if ": error: " in line]
            named = bool(errors) and all(line.startswith(f"{config}:") for line in errors)
        else:
            errors = [line for line in stderr.strip().splitlines() if line.startswith("error:")]
            # frf: a config whose loop samples too slowly for the measured band names the measurement
            named = len(errors) == 1 and (errors[0].startswith(f"error: {config}") or (
                args[0] == "frf" and errors[0].startswith(f"error: {measured}: line ")) or (
                "--log" in args and errors[0].startswith(f"error: {log}: line ")))
        if not named:
            return Outcome(code, stdout + stderr, "message")
        if any(out.iterdir()):
            return Outcome(code, stderr, "partial file")
    if code == 0 and case.must_refuse:
        return Outcome(code, stderr, "accepted invalid")
    return Outcome(code, stderr, "")


@dataclass(frozen=True)
class CSVCase:
    """A measured-response CSV (MEASURED) with one mutation: ``kind`` "cell" (row, column,
    value), "line" (a line replaced, inserted or deleted), "swap" (two rows exchanged)."""

    kind: str
    row: int
    column: int
    value: str
    log: bool = False
    """a logged time response (LOG, ``identify --log``) instead of MEASURED"""


def make_csv_case(rng: random.Random, log: bool = False) -> CSVCase:
    lines = (LOG if log else MEASURED).splitlines()
    return CSVCase(rng.choice(["cell", "cell", "line-replace", "line-insert", "line-delete", "swap"]),
                   rng.randrange(len(lines)), rng.randrange(4), rng.choice(CSV_DAMAGE + LOG_DAMAGE * log), log)


LOG_DAMAGE = ["time [h]", "gap_ref", "injection", "gap [mm]", "i", "current [kA]", "t", "1e-4"]
"""What a log mutation writes beside CSV_DAMAGE."""


def csv_text(case: CSVCase) -> str:
    lines = (LOG if case.log else MEASURED).splitlines()
    row = case.row
    if case.kind == "cell":
        cells = lines[row].split(",")
        cells[case.column] = case.value
        lines[row] = ",".join(cells)
    elif case.kind == "line-replace":
        lines[row] = case.value
    elif case.kind == "line-insert":
        lines.insert(row, case.value)
    elif case.kind == "line-delete":
        del lines[row]
    else:
        other = (row % (len(lines) - 1)) + 1
        row = max(row, 1)
        lines[row], lines[other] = lines[other], lines[row]
    return "\n".join(lines) + "\n"


def run_csv_case(case: CSVCase, folder: Path, config: Path = CONFIGS[-1]) -> Outcome:
    """``levtune frf`` on the mutated CSV: exit 0, or exit 2 with one "error:" line naming the
    CSV file (or the config), no plot written, never a traceback."""
    from click.testing import CliRunner

    from levtune import cli

    measured = folder / "measured.csv"
    measured.write_text(csv_text(case), encoding="utf-8")
    plot = folder / "out" / ("identified.toml" if case.log else "frf.png")
    plot.parent.mkdir()
    argv = (["identify", str(config), str(measured), "--log", "--free", "k_i,k_x", "-o", str(plot)] if case.log
            else ["frf", str(config), str(measured), "--what", "sensitivity", "--plot", str(plot)])
    try:
        with watchdog(WATCHDOG_S), CliRunner().isolation() as (_, err, _):
            code = cli.run(argv)
            sys.stderr.flush()
            stderr = err.getvalue().decode(errors="replace")
    except Hang as exc:
        return Outcome(None, str(exc), "hang")
    if "internal error:" in stderr or "Traceback" in stderr:
        return Outcome(code, stderr, "traceback")
    if code not in (0, 2):
        return Outcome(code, stderr, f"exit code {code}")
    if code == 2:
        errors = [line for line in stderr.strip().splitlines() if line.startswith("error:")]
        if len(errors) != 1 or not errors[0].startswith(f"error: {measured}: line "):
            return Outcome(code, stderr, "message")
        if plot.exists():
            return Outcome(code, stderr, "partial file")
    return Outcome(code, stderr, "")


def main(argv: list[str]) -> None:
    import argparse
    import collections
    import tempfile

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--seed", type=int, default=None)
    opts = parser.parse_args(argv)
    seed = opts.seed if opts.seed is not None else random.SystemRandom().randrange(2**32)
    rng = random.Random(seed)
    counts: collections.Counter[str] = collections.Counter()
    examples: dict[str, Case] = {}
    for _ in range(opts.runs):
        case = make_case(rng)
        with tempfile.TemporaryDirectory() as folder:
            outcome = run_case(case, Path(folder))
        label = outcome.problem or ("skipped" if outcome.code is None else f"exit {outcome.code}")
        counts[label] += 1
        examples.setdefault(label, case)
    print(f"seed {seed}, {opts.runs} runs:")
    for label in ("exit 0", "exit 1", "exit 2", "skipped", "traceback", "hang", "message",
                  "partial file", "accepted invalid"):
        print(f"  {label:17s} {counts.get(label, 0)}")
    for label, case in examples.items():
        if label not in ("exit 0", "exit 1", "exit 2", "skipped"):
            shown = repr(case.value)
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            print(f"  e.g. {label}: {case.config.name} {'.'.join(case.path)} {case.kind} {shown} "
                  f"{' '.join(case.command)}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    main(sys.argv[1:])
