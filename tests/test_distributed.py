"""Batch chunks on a dask.distributed cluster (``--scheduler`` / LEVTUNE_SCHEDULER, levtune.chunks):
the same bytes as in-process for ``levtune envelope`` and ``levtune simulate --monte-carlo``,
the results in chunk order whatever order the chunks finish in, a scheduler that cannot be
used refused as a user error, and no dask import on the in-process path."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest
from conftest import PAPER_CONFIG, run_cli
from test_envelope_config import PAPER_TEXT

from levtune import chunks
from levtune.errors import ConfigError

SMALL = PAPER_TEXT.replace("grid = [21, 21, 3]", "grid = [3, 3, 2]").replace("samples = 10000", "samples = 200")
SMALL_CHUNK = 64
"""Envelope points per chunk in these tests (envelope.run.CHUNK is 5000): several chunks per set."""


FINISHED: list[str] = []
"""The keys of the tasks the test cluster has finished, in that order."""


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes on this machine, closed after the module."""
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed "
                                      "(pip install '.[test]' or 'levtune[distributed]')")
    from distributed.diagnostics.plugin import SchedulerPlugin

    class Finished(SchedulerPlugin):
        def transition(self, key, start, finish, *args, **kwargs):
            if finish == "memory":
                FINISHED.append(str(key))

    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as local:
        local.scheduler.add_plugin(Finished(), name="levtune-tests-finished")
        yield local


@pytest.fixture()
def small(tmp_path, monkeypatch):
    """The paper config with a small [envelope], analysed SMALL_CHUNK points at a time."""
    from levtune.envelope import run as envelope_run

    monkeypatch.setattr(envelope_run, "CHUNK", SMALL_CHUNK)
    monkeypatch.delenv(chunks.ENV, raising=False)
    path = tmp_path / "paper.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


def _tasks(prefix: str) -> int:
    """How many tasks of the function ``prefix`` the cluster has finished so far."""
    return sum(key.startswith(prefix + "-") for key in FINISHED)


def test_envelope_json_and_csv_are_the_same_bytes_on_the_cluster(cluster, small, tmp_path):
    here_csv, there_csv = tmp_path / "here.csv", tmp_path / "there.csv"
    here = run_cli("envelope", small, "--json")
    assert run_cli("envelope", small, "--csv", here_csv).returncode == 0
    before = _tasks("analyse_chunk")
    there = run_cli("envelope", small, "--json", "--scheduler", cluster.scheduler_address)
    assert there.returncode == 0, there.stderr
    # the grids, the tolerance corners and the units: at least one chunk each went to the workers
    assert _tasks("analyse_chunk") - before >= 6
    assert there.stdout == here.stdout and '"yield"' in here.stdout
    result = run_cli("envelope", small, "--csv", there_csv, "--scheduler", cluster.scheduler_address)
    assert result.returncode == 0, result.stderr
    assert there_csv.read_bytes() == here_csv.read_bytes()


def test_simulate_monte_carlo_is_the_same_bytes_on_the_cluster(cluster, small, monkeypatch):
    from levtune.simulation import batch

    monkeypatch.setattr(batch, "TRACE_BUDGET", 1.0)  # chunks of 8 runs: 2 chunks
    args = ("simulate", small, "--monte-carlo", "16", "--seed", "3", "--json")
    here = run_cli(*args)
    assert here.returncode == 0, here.stderr
    before = _tasks("simulate_chunk")
    there = run_cli(*args, "--scheduler", cluster.scheduler_address)
    assert there.returncode == 0, there.stderr
    assert _tasks("simulate_chunk") - before == 2
    assert there.stdout == here.stdout and '"monte_carlo"' in here.stdout


@pytest.mark.slow
def test_the_environment_variable_names_the_scheduler(cluster, small, monkeypatch):
    here = run_cli("envelope", small, "--json")
    monkeypatch.setenv(chunks.ENV, cluster.scheduler_address)
    before = _tasks("analyse_chunk")
    there = run_cli("envelope", small, "--json")
    assert there.returncode == 0, there.stderr
    assert _tasks("analyse_chunk") > before and there.stdout == here.stdout
    # --scheduler wins over the variable
    monkeypatch.setenv(chunks.ENV, "tcp://127.0.0.1:1")
    assert run_cli("envelope", small, "--json", "--scheduler", cluster.scheduler_address).stdout == here.stdout


def _slow(chunk):
    """A chunk that takes the longer the earlier it comes."""
    index, count = chunk
    time.sleep(0.1 * (count - 1 - index))
    return index * index, os.getpid()


def _fails_on_two(chunk):
    if chunk == 2:
        raise ConfigError("chunk 2 is bad", key="some.key")
    return chunk


def test_results_come_in_chunk_order_whatever_order_they_finish_in(cluster):
    finished: list[int] = []
    count = 8
    out = chunks.map_chunks(_slow, [(i, count) for i in range(count)], cluster.scheduler_address,
                            progress=finished.append)
    assert [square for square, _ in out] == [i * i for i in range(count)]
    assert sorted(finished) == list(range(count))
    assert all(pid != os.getpid() for _, pid in out)  # run by the workers
    here: list[int] = []
    assert chunks.map_chunks(_slow, [(i, 3) for i in range(3)], progress=here.append) == [
        (i * i, os.getpid()) for i in range(3)]
    assert here == [0, 1, 2]


def test_a_config_error_in_a_chunk_comes_back_as_itself(cluster):
    with pytest.raises(ConfigError) as raised:
        chunks.map_chunks(_fails_on_two, range(5), cluster.scheduler_address)
    assert raised.value.key == "some.key" and raised.value.message == "chunk 2 is bad"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", ["envelope", "simulate"])
def test_an_unreachable_scheduler_exits_2_naming_the_option_and_writes_nothing(small, tmp_path, command):
    pytest.importorskip("distributed", reason="dask.distributed is not installed: nothing to connect with")
    out = tmp_path / "out.csv"
    address = f"tcp://127.0.0.1:{_free_port()}"
    extra = ("--monte-carlo", "4") if command == "simulate" else ()
    result = run_cli(command, small, *extra, "--csv", out, "--scheduler", address)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0] and chunks.ENV in lines[0] and address in lines[0]
    assert "Traceback" not in result.stderr and not out.exists() and not result.stdout


@pytest.mark.parametrize("address, text", [("foo", "no dask scheduler address"),
                                           ("http://10.0.0.5:8786", "no dask scheduler address")])
def test_a_malformed_address_is_refused(small, address, text):
    pytest.importorskip("distributed", reason="dask.distributed is not installed: the address is not parsed")
    result = run_cli("envelope", small, "--scheduler", address)
    assert result.returncode == 2 and text in result.stderr and "--scheduler" in result.stderr


def test_something_else_listening_is_refused_within_the_timeout(small, monkeypatch):
    pytest.importorskip("distributed", reason="dask.distributed is not installed: nothing to connect with")
    monkeypatch.setattr(chunks, "CONNECT_TIMEOUT", 1.0)
    unraisable: list = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    with socket.socket() as silent:  # accepts connections, says nothing
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = "tcp://127.0.0.1:%d" % silent.getsockname()[1]
        result = run_cli("envelope", small, "--json", "--scheduler", address)
    assert result.returncode == 2 and "cannot reach a dask scheduler" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not result.stdout
    import gc

    gc.collect()  # the failed client goes without trying to close a connection it never had
    assert not unraisable


PROBE = (
    "import sys\n"
    "{block}"
    "from levtune import cli\n"
    "for argv in {runs!r}:\n"
    "    print('EXIT', cli.run(argv), file=sys.stderr)\n"
    "print('LOADED', [m for m in ('dask', 'distributed') if m in sys.modules], file=sys.stderr)\n"
)


def _probe(*runs: list, block: str = "") -> subprocess.CompletedProcess:
    """Run the CLI on each argv of ``runs`` in one fresh process; stderr says what each exited
    with and which of dask and distributed got imported."""
    env = {k: v for k, v in os.environ.items() if k != chunks.ENV}
    script = PROBE.format(block=block, runs=[[str(a) for a in argv] for argv in runs])
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)


def test_in_process_runs_import_no_dask(tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text(SMALL, encoding="utf-8")
    result = _probe(["envelope", path, "--json"], ["simulate", path, "--monte-carlo", "4", "--json"], ["--help"],
                    ["design", PAPER_CONFIG])
    assert result.stderr.count("EXIT 0") == 4 and "LOADED []" in result.stderr, result.stderr[-500:]


def test_without_dask_a_scheduler_asks_for_the_extra(tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text(SMALL, encoding="utf-8")
    out = tmp_path / "envelope.csv"
    blocked = "sys.modules['dask'] = sys.modules['distributed'] = None\n"
    result = _probe(["envelope", path, "--csv", out, "--scheduler", "tcp://127.0.0.1:8786"], block=blocked)
    lines = [line for line in result.stderr.splitlines() if not line.startswith(("EXIT", "LOADED"))]
    assert "EXIT 2" in result.stderr and len(lines) == 1, result.stderr
    assert "--scheduler" in lines[0] and "pip install 'levtune[distributed]'" in lines[0]
    assert "Traceback" not in result.stderr and not out.exists()
