"""Work in a forked worker: results, errors and deaths reach the parent; the relaxed cold start run in a worker
during the NLP build gives the library it gives in the parent, bit for bit."""

from __future__ import annotations

import dataclasses
import io
import os
import time
from pathlib import Path

import numpy as np
import pytest

from hybridopt.solve import continuation, forked
from hybridopt.solve.forked import ForkedTask, ForkedTaskError, can_fork
from hybridopt.solve.library import build
from hybridopt.solve.nlp import SolveError
from hybridopt.transcription.multiple_shooting import GaitTranscription

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "robots" / "rabbit" / "run.yaml"
WALK = ROOT / "robots" / "rabbit" / "walk.yaml"

pytestmark = pytest.mark.skipif(not can_fork(), reason="no fork on this platform: the work runs in the parent")


def test_result_is_computed_in_a_child_and_travels_back():
    parent = os.getpid()
    task = ForkedTask(lambda _: (os.getpid(), np.arange(5.0) ** 2), "squares")
    pid, value = task.result()
    assert pid != parent
    np.testing.assert_array_equal(value, [0.0, 1.0, 4.0, 9.0, 16.0])
    with pytest.raises(ForkedTaskError, match="already taken"):
        task.result()


def test_posted_messages_arrive_in_order_before_the_result(monkeypatch):
    def work(post):
        for i in range(3):
            post(("step", i, os.getpid()))
        return "done"

    task = ForkedTask(work, "poster")
    assert task.result() == "done"
    messages = task.poll()
    assert [m[1] for m in messages] == [0, 1, 2] and all(m[2] != os.getpid() for m in messages)
    assert task.poll() == []
    monkeypatch.setattr(forked, "can_fork", lambda: False)  # no fork: the same, computed in place
    inline = ForkedTask(work, "poster")
    assert inline.poll() == [] and inline.result() == "done"
    assert [m[1:] for m in inline.poll()] == [(i, os.getpid()) for i in range(3)]


def test_an_exception_in_the_child_is_raised_in_the_parent_with_its_traceback():
    def work(_post):
        raise ValueError("no such frame: left_toe")

    with pytest.raises(ForkedTaskError, match=r"(?s)broken failed in its worker process.*no such frame: left_toe"):
        ForkedTask(work, "broken").result()


def test_a_child_that_dies_is_reported_with_its_exit_code():
    with pytest.raises(ForkedTaskError, match=r"ended \(exit code 3\) without a result"):
        ForkedTask(lambda _: os._exit(3), "doomed").result()


def test_cancel_stops_a_running_child():
    task = ForkedTask(lambda _: time.sleep(60), "sleeper")
    began = time.perf_counter()
    task.cancel()
    assert time.perf_counter() - began < 5.0
    with pytest.raises(ForkedTaskError, match="already taken or the task was cancelled"):
        task.result()


def _relaxed_rabbit_run() -> GaitTranscription:
    robot, config, _ = build(RUN)
    return GaitTranscription(robot, dataclasses.replace(config, cold_start="relaxed"))


def test_relaxed_start_in_a_worker_gives_the_same_library_bit_for_bit(monkeypatch):
    tr = _relaxed_rabbit_run()
    speeds = [1.6, 1.4]
    original = continuation.relaxed_solution

    def tagged(*args, **kwargs):  # the summary line says which process computed the relaxed stage
        stage = original(*args, **kwargs)
        return dataclasses.replace(stage, summary=f"{stage.summary} [pid {os.getpid()}]")

    monkeypatch.setattr(continuation, "relaxed_solution", tagged)
    monkeypatch.setattr(continuation, "usable_cores", lambda: 2)
    logs, reports = {}, {}
    for parallel in (True, False):
        monkeypatch.setattr(continuation, "PARALLEL_COLD_START", parallel)
        logs[parallel] = io.StringIO()
        reports[parallel] = continuation.solve_library(tr, speeds, log=logs[parallel])
    assert f"[pid {os.getpid()}]" not in logs[True].getvalue()
    assert f"[pid {os.getpid()}]" in logs[False].getvalue()
    for parallel in (True, False):
        assert logs[parallel].getvalue().count("relaxed start") == 1
        assert reports[parallel].relaxed_stage_s > 0.0
    assert "in a worker beside the NLP build" in logs[True].getvalue()
    assert "in a worker" not in logs[False].getvalue()
    assert list(reports[True].gaits) == list(reports[False].gaits)
    for name, gait in reports[True].gaits.items():
        other = reports[False].gaits[name]
        for attribute in ("q", "v", "tau", "bezier", "domain_durations"):
            np.testing.assert_array_equal(getattr(gait, attribute), getattr(other, attribute), err_msg=name)
    assert reports[True].iterations == reports[False].iterations


def test_a_seeded_start_starts_no_worker(monkeypatch):
    """With a stored start the relaxed stage is not needed (unless the seeded solve fails): nothing is forked."""
    tr = _relaxed_rabbit_run()
    cold = continuation.solve_library(tr, [1.6], log=None)
    from hybridopt.solve.seed import decision_vector

    started = []
    monkeypatch.setattr(continuation, "ForkedTask", lambda *a, **k: started.append(a) or pytest.fail("forked"))
    seeded = continuation.solve_library(tr, [1.6], log=None, start=(decision_vector(tr, cold.gaits["v1_600"]), "x"))
    assert not started and seeded.relaxed_stage_s == 0.0


WALK_SPEEDS = [0.35, 0.45, 0.55, 0.65, 0.75, 0.85]


def _walk_library(
    monkeypatch, min_solve_s: float, fork: bool = True, speeds=WALK_SPEEDS, continuation_kind: str = "interleaved"
):
    _, config, tr = build(WALK)
    tr.config = dataclasses.replace(config, continuation=continuation_kind)  # the NLP does not depend on it
    monkeypatch.setattr(continuation, "PARALLEL_CHAINS_MIN_SOLVE_S", min_solve_s)
    monkeypatch.setattr(continuation, "usable_cores", lambda: 2)
    monkeypatch.setattr(forked, "can_fork", lambda: fork)
    log = io.StringIO()
    return continuation.solve_library(tr, speeds, config.ipopt, log=log), log.getvalue()


def test_two_interleaved_chains_give_the_one_chain_library(monkeypatch):
    """Every other speed in a worker: bit for bit what the same two chains give in one process (forking
    unavailable, or solves too cheap for a process), the gaits of one chain to the solver's tolerance, and the
    progress table in speed order."""
    parallel, log = _walk_library(monkeypatch, 0.0)
    inline, _ = _walk_library(monkeypatch, 0.0, fork=False)
    cheap, cheap_log = _walk_library(monkeypatch, float("inf"))
    sequential, _ = _walk_library(monkeypatch, 0.0, continuation_kind="sequential")  # the default: one chain
    names = [continuation.gait_name(s) for s in WALK_SPEEDS]
    assert list(parallel.gaits) == list(inline.gaits) == list(cheap.gaits) == list(sequential.gaits) == names
    for text in (log, cheap_log):
        rows = [line.split()[0] for line in text.splitlines() if line.strip()[:1].isdigit() and "Solve" in line]
        assert rows == [f"{s:.3f}" for s in WALK_SPEEDS]
    assert parallel.iterations == inline.iterations == cheap.iterations != sequential.iterations
    assert len(parallel.solve_times_s) == len(WALK_SPEEDS)
    for name in names:
        a, c = parallel.gaits[name], sequential.gaits[name]
        for other in (inline.gaits[name], cheap.gaits[name]):
            for attribute in ("q", "v", "tau", "bezier", "domain_durations"):
                np.testing.assert_array_equal(getattr(a, attribute), getattr(other, attribute), err_msg=name)
        np.testing.assert_allclose(a.q, c.q, atol=1e-5, err_msg=name)
        assert a.step_length == pytest.approx(c.step_length, abs=1e-6)


def test_split_chains_give_the_one_chain_library(monkeypatch):
    """The slower half in a worker, reached in one long step from the first gait: bit for bit what the same two
    chains give in one process, the gaits of one chain to the solver's tolerance, the table in speed order."""
    parallel, log = _walk_library(monkeypatch, 0.0, continuation_kind="split")
    inline, _ = _walk_library(monkeypatch, 0.0, fork=False, continuation_kind="split")
    cheap, _ = _walk_library(monkeypatch, float("inf"), continuation_kind="split")  # both chains in this process
    single, _ = _walk_library(monkeypatch, 0.0, continuation_kind="sequential")
    names = [continuation.gait_name(s) for s in WALK_SPEEDS]
    assert list(parallel.gaits) == list(inline.gaits) == list(cheap.gaits) == list(single.gaits) == names
    rows = [line.split()[0] for line in log.splitlines() if line.strip()[:1].isdigit() and "Solve" in line]
    assert rows == [f"{s:.3f}" for s in WALK_SPEEDS]
    assert parallel.iterations == inline.iterations == cheap.iterations
    for name in names:
        np.testing.assert_array_equal(parallel.gaits[name].q, cheap.gaits[name].q, err_msg=name)
    # this process walks the first four speeds as the one chain does, bit for bit; the worker reaches the fifth in
    # one long step from the first gait
    assert parallel.iterations[:4] == single.iterations[:4]
    np.testing.assert_array_equal(parallel.gaits[names[3]].q, single.gaits[names[3]].q)
    assert not np.array_equal(parallel.gaits[names[4]].q, single.gaits[names[4]].q)
    for name in names:
        a, b, c = parallel.gaits[name], inline.gaits[name], single.gaits[name]
        for attribute in ("q", "v", "tau", "bezier", "domain_durations"):
            np.testing.assert_array_equal(getattr(a, attribute), getattr(b, attribute), err_msg=name)
        np.testing.assert_allclose(a.q, c.q, atol=1e-5, err_msg=name)
        assert a.step_length == pytest.approx(c.step_length, abs=1e-6)


def test_one_core_runs_everything_in_this_process(monkeypatch):
    real_task = continuation.ForkedTask

    def in_process_only(*args, fork: bool = True, **kwargs):
        if fork:
            pytest.fail("forked on one core")
        return real_task(*args, fork=fork, **kwargs)

    monkeypatch.setattr(continuation, "ForkedTask", in_process_only)
    monkeypatch.setattr(continuation, "usable_cores", lambda: 1)
    monkeypatch.setattr(continuation, "PARALLEL_CHAINS_MIN_SOLVE_S", 0.0)
    tr = _relaxed_rabbit_run()
    tr.config = dataclasses.replace(tr.config, continuation="interleaved")
    report = continuation.solve_library(tr, [1.6, 1.5, 1.4], log=None)
    assert len(report.gaits) == 3 and report.relaxed_stage_s > 0.0


def test_a_failure_in_the_worker_chain_names_its_speed(monkeypatch):
    """The worker's chain holds the second speed; it cannot be walked (6 m/s): the error names it."""
    with pytest.raises(SolveError, match=r"gait at speed 6\.0 m/s did not converge"):
        _walk_library(monkeypatch, 0.0, speeds=[0.35, 6.0, 0.45, 0.55])


@dataclasses.dataclass
class _FakeResult:
    converged: bool
    status: str = "Infeasible_Problem_Detected"
    iterations: int = 3
    solve_time_s: float = 0.1
    function_time_s: float = 0.0

    def diagnostic(self) -> str:
        return "  speed at start: violated by 1"


@dataclasses.dataclass
class _FakeStepper:
    """Chains whose steps fail or take long where told to: the two-chain bookkeeping without solving."""

    fail: set[int]
    slow: set[int]

    def chain(self, start, steps, post) -> None:
        for index, speed in steps:
            if index in self.slow:
                time.sleep(0.5)
            ok = index not in self.fail
            post(continuation.GaitStep(index, speed, _FakeResult(ok), "gait" if ok else None, [f"row {index}"]))
            if not ok:
                return


@pytest.mark.parametrize(
    ("kind", "fail", "slow", "named"),
    [
        # interleaved: the worker holds 1, 3, 5; this process 2, 4, 6
        ("interleaved", {3}, {2}, 3),  # the worker fails after its first step, while this process is still busy
        ("interleaved", {2}, {1}, 2),  # this process fails while the worker's earlier speed is still being solved
        ("interleaved", {1, 2}, {1}, 1),  # both fail: the earlier speed is named, though this process saw its own first
        ("interleaved", {4}, {1, 3}, 4),
        ("interleaved", set(), {2}, None),
        # split: this process holds 1, 2, 3; the worker 4, 5, 6
        ("split", {5}, {1}, 5),  # the worker fails early: this process still walks all of its (earlier) speeds
        ("split", {2}, {4}, 2),  # this process fails while the worker is busy with later speeds
        ("split", {2, 4}, {1}, 2),  # both fail: the earlier speed is named, though the worker failed first
        ("split", set(), {3, 5}, None),
    ],
)
def test_two_chains_report_the_first_failure_in_speed_order(monkeypatch, kind, fail, slow, named):
    log = io.StringIO()
    table = continuation._Table(log)
    first = continuation.GaitStep(0, 0.0, _FakeResult(True), "gait", ["row 0"])
    table.add(first)
    here, there = continuation._chains(kind, [(i, float(i)) for i in range(1, 7)])
    if named is None:
        continuation._two_chains(_FakeStepper(fail, slow), first, here, there, table)
        assert [s.index for s in table.steps()] == list(range(7))
    else:
        with pytest.raises(SolveError, match=rf"gait at speed {float(named)} m/s did not converge"):
            continuation._two_chains(_FakeStepper(fail, slow), first, here, there, table)
    rows = log.getvalue().split()
    printed = [int(r) for r in rows if r.isdigit()]
    assert printed == list(range(len(printed)))  # in speed order, no gaps
    # every row up to the failing one (itself included) is shown; without a failure, all of them
    assert len(printed) == 7 if named is None else len(printed) > named


def test_split_chains_hold_contiguous_halves_the_slower_and_shorter_in_the_worker():
    rest = [(i, 3.0 - 0.1 * i) for i in range(1, 20)]
    here, there = continuation._chains("split", rest)
    assert here == rest[:10] and there == rest[10:]
    here, there = continuation._chains("split", rest[:4])
    assert here == rest[:2] and there == rest[2:4]
    here, there = continuation._chains("interleaved", rest[:5])
    assert [i for i, _ in here] == [2, 4] and [i for i, _ in there] == [1, 3, 5]
