"""The continuation graph and its execution on Dask: the graph's shape, the same gaits on a local cluster as in
one process (bit for bit), the relaxed stage as a task beside the NLP build, failures named by speed, and a
separately started scheduler and worker reached with --scheduler."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import hybridopt.solve.cluster as cluster_module
from hybridopt.cli import main
from hybridopt.gaitlib import GaitLibrary
from hybridopt.interrupts import sigint_held
from hybridopt.problem import ColdStart, Continuation, ProblemConfig
from hybridopt.solve.cluster import engine
from hybridopt.solve.graph import SolveTask, chains, continuation_graph, solve_library, solve_on_cluster
from hybridopt.solve.library import build
from hybridopt.solve.nlp import SolveError
from hybridopt.transcription.multiple_shooting import GaitTranscription
from tests import ROOT

RUN = ROOT / "robots" / "rabbit" / "run.yaml"
WALK = ROOT / "robots" / "rabbit" / "walk.yaml"
WALK_SPEEDS = [0.35, 0.45, 0.55, 0.65, 0.75, 0.85]
ATTRIBUTES = ("q", "v", "tau", "bezier", "domain_durations")


@pytest.fixture(scope="module")
def client():
    """One local cluster of two workers for the module: starting one costs seconds."""
    with engine(n_workers=2) as c:
        yield c


def test_the_graph_lists_parents_first_in_the_problems_chains():
    speeds = [3.0 - 0.1 * i for i in range(20)]
    rest = list(enumerate(speeds))[1:]
    assert chains("split", rest) == [rest[:10], rest[10:]]  # the slower and shorter half second
    assert chains("split", rest[:4]) == [rest[:2], rest[2:4]]
    assert [[i for i, _ in c] for c in chains("interleaved", rest[:5])] == [[2, 4], [1, 3, 5]]
    assert chains("sequential", rest) == [rest] and chains("split", rest[:1]) == [rest[:1]]
    tasks = continuation_graph(speeds, "split")
    assert sorted(t.index for t in tasks) == list(range(20))
    assert tasks[0] == SolveTask(0, 3.0, None, 0)
    seen: set[int] = set()
    for task in tasks:
        assert task.parent is None or task.parent in seen
        seen.add(task.index)
    # the second chain starts from the first gait in one long step, then walks at the library's steps
    around = [(t.index, t.parent, t.lane) for t in tasks if t.index in (10, 11, 12)]
    assert around == [(10, 9, 0), (11, 0, 1), (12, 11, 1)]
    assert [t.parent for t in continuation_graph(speeds[:3])] == [None, 0, 1]
    assert continuation_graph([]) == []


def _walk(kind: str) -> tuple[ProblemConfig, GaitTranscription]:
    _, config, tr = build(WALK)
    config = config.with_solve(continuation=Continuation(kind))
    tr.config = config  # the NLP does not depend on it
    return config, tr


def _rows(text: str) -> list[str]:
    return [line.split()[0] for line in text.splitlines() if line.strip()[:1].isdigit() and "Solve" in line]


def _same(a, b) -> None:
    assert list(a.gaits) == list(b.gaits)
    for name, gait in a.gaits.items():
        for attribute in ATTRIBUTES:
            np.testing.assert_array_equal(getattr(gait, attribute), getattr(b.gaits[name], attribute), err_msg=name)
    assert a.iterations == b.iterations


@pytest.mark.parametrize("kind", ["split", "interleaved", "sequential"])
def test_a_local_cluster_gives_the_serial_library_bit_for_bit(client, kind):
    """Each worker builds the NLP itself; the gaits are those one process gives, the table in speed order."""
    config, tr = _walk(kind)
    serial = solve_library(tr, WALK_SPEEDS, config.solve.ipopt, log=None)
    log = io.StringIO()
    distributed, side = solve_on_cluster(client, config, WALK_SPEEDS, config.solve.ipopt, log=log)
    assert side is None
    _same(distributed, serial)
    assert _rows(log.getvalue()) == [f"{s:.3f}" for s in WALK_SPEEDS]
    assert distributed.build_time_s > 0 and distributed.n_variables == tr.nlp.n_variables


def test_two_chains_run_on_two_workers_and_a_chain_on_one(client):
    """Dask's locality would keep every task on the first gait's worker: each chain is hinted onto its own."""
    from distributed import get_task_stream

    for kind, n_workers in (("split", 2), ("sequential", 1)):
        config, _ = _walk(kind)
        with get_task_stream(client) as stream:
            solve_on_cluster(client, config, WALK_SPEEDS, config.solve.ipopt, log=None)
        warm = {r["worker"] for r in stream.data if str(r["key"]).startswith("_warm")}
        assert len(warm) == n_workers, (kind, warm)


def test_a_chain_waits_for_its_busy_worker_instead_of_moving(client):
    """With the second lane's worker busy, the first lane's worker runs out of work while the second chain's gaits
    wait for theirs: they stay there (work stealing is off on a local cluster), so no chain swaps workers and no
    solution travels between them."""
    from distributed import get_task_stream

    config, _ = _walk("split")
    first, second = sorted(client.scheduler_info()["workers"])
    blocker = client.submit(time.sleep, 6, workers=[second], pure=False)
    with get_task_stream(client) as stream:
        solve_on_cluster(client, config, WALK_SPEEDS, config.solve.ipopt, log=None)
    blocker.result()
    lanes = {task.index: task.lane for task in continuation_graph(WALK_SPEEDS, "split")}
    warm = sorted(
        (r["startstops"][-1]["start"], r["startstops"][-1]["stop"], r["worker"])
        for r in stream.data
        if str(r["key"]).startswith("_warm")
    )
    sleep_end = next(r["startstops"][-1]["stop"] for r in stream.data if str(r["key"]).startswith("sleep"))
    on_first = [w for w in warm if w[2] == first]
    on_second = [w for w in warm if w[2] == second]
    assert len(on_first) == sum(lane == 0 for lane in lanes.values()) - 1  # lane 0's warm gaits, all there
    assert len(on_second) == sum(lane == 1 for lane in lanes.values())
    assert max(stop for _, stop, _ in on_first) < sleep_end  # the first worker was idle while the others waited
    assert min(start for start, _, _ in on_second) >= sleep_end


def test_the_relaxed_stage_is_a_task_beside_the_build_and_changes_nothing(client):
    robot, config, _ = build(RUN)
    config = config.with_solve(cold_start=ColdStart.RELAXED)
    tr = GaitTranscription(robot, config)
    speeds = [1.6, 1.4]
    serial_log, log = io.StringIO(), io.StringIO()
    serial = solve_library(tr, speeds, log=serial_log)
    distributed, _ = solve_on_cluster(client, config, speeds, log=log)
    _same(distributed, serial)
    assert "in a worker beside the NLP build" in log.getvalue()
    assert "in a worker" not in serial_log.getvalue() and serial_log.getvalue().count("relaxed start") == 1
    assert distributed.relaxed_stage_s > 0.0 and distributed.relaxed_iterations == serial.relaxed_iterations


def test_with_a_worker_to_spare_the_relaxed_stage_runs_beside_every_lanes_build():
    """Two lanes on three workers: the stage goes to the worker without a lane, so neither lane's build waits."""
    from distributed import get_task_stream

    _, config, _ = build(RUN)
    config = config.with_solve(cold_start=ColdStart.RELAXED, continuation=Continuation("split"))
    with engine(n_workers=3) as three, get_task_stream(three) as stream:
        solve_on_cluster(three, config, [1.6, 1.5, 1.4], log=None)
    ran_on = {}
    for record in stream.data:
        ran_on.setdefault(str(record["key"]).split("-")[0], set()).add(record["worker"])
    assert len(ran_on["_build"]) == 2 and len(ran_on["_relaxed_stage"]) == 1
    assert ran_on["_relaxed_stage"].isdisjoint(ran_on["_build"])


def test_a_workers_tasks_allocate_from_the_main_heap(client):
    """Tasks run in a thread of the worker's pool; with one malloc arena (WORKER_ENV) that thread allocates from
    the main heap, whose trim and mmap thresholds the NLP build raises, not from an arena of its own."""

    def heaps_after_allocating() -> int:  # defined here: sent to the worker by value
        import ctypes
        import ctypes.util
        import os
        import tempfile

        libc = ctypes.CDLL(ctypes.util.find_library("c"))
        if not hasattr(libc, "malloc_info"):
            return 0
        libc.fopen.restype = ctypes.c_void_p
        libc.fopen.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
        libc.fclose.argtypes = [ctypes.c_void_p]
        libc.malloc_info.argtypes = [ctypes.c_int, ctypes.c_void_p]
        blocks = [bytearray(1 << 20) for _ in range(64)]  # 64 MiB from malloc, in this thread's arena
        fd, path = tempfile.mkstemp()
        os.close(fd)
        stream = libc.fopen(path.encode(), b"w")
        libc.malloc_info(0, stream)
        libc.fclose(stream)
        with open(path) as f:
            text = f.read()
        os.unlink(path)
        del blocks
        return text.count("<heap nr=")

    heaps = client.submit(heaps_after_allocating, pure=False).result()
    if heaps == 0:
        pytest.skip("no glibc malloc_info here")
    assert heaps == 1


def test_a_local_worker_keeps_its_errors_but_not_a_closing_schedulers(client):
    """A stopped solve closes its cluster's scheduler, and a worker's heartbeat may reach it before the close
    message does: a local worker drops that report (it printed a traceback under a clean stop), and the report of a
    task that raised (the solve names it in a line), and keeps its other errors."""

    def kept(message: str) -> bool:  # defined here: sent to the workers by value
        import logging

        record = logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, message, None, None)
        return bool(logging.getLogger("distributed.worker").filter(record))  # 3.12 answers the record itself

    for message, expected in [
        ("Failed to communicate with scheduler during heartbeat.", False),
        ("Compute Failed", False),
        ("Unexpected worker error", True),
    ]:
        answers = client.run(kept, message)
        assert len(answers) == 2 and all(keep is expected for keep in answers.values()), (message, answers)


def test_a_failure_names_its_speed(client):
    """The second chain holds 6 m/s, which cannot be walked: the error names it."""
    config, _ = _walk("interleaved")
    speeds = [0.35, 6.0, 0.45, 0.55]
    with pytest.raises(SolveError, match=r"gait at speed 6\.0 m/s did not converge"):
        solve_on_cluster(client, config, speeds, config.solve.ipopt, log=None)


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("tcp://127.0.0.1:1", "no scheduler reachable there"),
        ("tcp://127.0.0.1:99999", "port 99999 is not a TCP port"),
    ],
)
def test_a_scheduler_that_cannot_be_there_is_said_at_once(tmp_path: Path, address: str, message: str, capsys):
    began = time.monotonic()
    assert main(["solve", str(WALK), "-o", str(tmp_path / "x.h5"), "--speeds", "0.45", "--scheduler", address]) == 2
    assert f"--scheduler {address}: {message}" in capsys.readouterr().err
    assert time.monotonic() - began < cluster_module.CONNECT_TIMEOUT_S


def test_a_ctrl_c_while_a_cluster_starts_is_raised_once_it_has_started():
    """Raised mid-start, it left a half-built cluster that nothing closed (Dask's exit hook failed on it)."""
    import os
    import signal

    reached_the_end = False
    with pytest.raises(KeyboardInterrupt), sigint_held():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # a signal is handled between bytecodes: it would have been raised here
        reached_the_end = True
    assert reached_the_end
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_problem_that_does_not_build_is_one_named_line(tmp_path: Path, capfd):
    """An IPOPT option that does not exist fails every worker's build: the error names it, once, without the
    worker's own report of the failed task."""
    text = WALK.read_text().replace("ipopt: {mu_init: 1.0e-4}", "ipopt: {mu_init: 1.0e-4, max_iterr: 3}")
    assert "max_iterr" in text
    problem = WALK.with_name(f"test_unbuildable_{os.getpid()}.yaml")
    problem.write_text(text)
    try:
        assert main(["solve", str(problem), "-o", str(tmp_path / "x.h5"), "--speeds", "0.45", "0.55"]) == 2
    finally:
        problem.unlink()
    err = capfd.readouterr().err
    assert "building its NLP on a worker failed: No such IPOPT option: max_iterr" in err, err
    assert "Compute Failed" not in err and "Traceback" not in err


def test_scheduler_address_solves_on_a_separately_started_cluster(tmp_path: Path, capsys, monkeypatch):
    """`dask scheduler` and `dask worker` started on loopback (as docs/solving.md shows), then `solve --scheduler` and
    `sweep --scheduler`; before the worker is there, a solve says the cluster has none instead of waiting."""
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = subprocess.Popen(
        [*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(scheduler_file)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        monkeypatch.setattr(cluster_module, "WORKER_WAIT_S", 1.0)
        lonely = main(["solve", str(WALK), "-o", str(tmp_path / "x.h5"), "--speeds", "0.45", "--scheduler", address])
        assert lonely == 2 and f"--scheduler {address}: the cluster has no worker after 1 s" in capsys.readouterr().err
        monkeypatch.undo()
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        out = tmp_path / "walk.h5"
        code = main(["solve", str(WALK), "-o", str(out), "--speeds", "0.45", "0.55", "--scheduler", address])
        assert code == 0, capsys.readouterr().err
        assert GaitLibrary.open(out).names == ["v0_450", "v0_550"]
        assert "0.550 Solve_Succeeded" in capsys.readouterr().out
        sweep = tmp_path / "sweep"
        code = main(["sweep", str(WALK), "--grid", "speed=0.45,0.55", "-o", str(sweep), "--scheduler", address])
        assert code == 0, capsys.readouterr().err
        assert GaitLibrary.open(sweep / "rabbit_walk.h5").names == ["v0_450", "v0_550"]
        assert "1 worker(s)" in capsys.readouterr().out
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=30)
