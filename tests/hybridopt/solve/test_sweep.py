"""Sweeps over a grid of problem parameters on the Dask engine: the grid's graph, the same gaits on a cluster as in
one process (and as the library solve's chain), a worker killed mid-solve (retried once, then its gait failed with
the reason), the folder written whole or not at all, and Ctrl-C leaving no file and no process."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybridopt.cli import main
from hybridopt.errors import ConfigError
from hybridopt.gaitlib import GaitLibrary
from hybridopt.solve.cluster import engine
from hybridopt.solve.graph import solve_library
from hybridopt.solve.grid import (
    Axis,
    GridError,
    check_axes,
    critical_path,
    grid_graph,
    parse_axis,
    parse_seed,
    spread_seeds,
)
from hybridopt.solve.library import build
from hybridopt.solve.sweep import SweepError, load_sweep, run_sweep, variant_problem, write_sweep
from tests import ROOT

WALK = ROOT / "robots" / "rabbit" / "walk.yaml"
ATTRIBUTES = ("q", "v", "tau", "bezier", "domain_durations")
GRID = [Axis("speed", (0.35, 0.45, 0.55)), Axis("period", (0.4, 0.45))]


@pytest.fixture(scope="module")
def client():
    """One local cluster of two workers for the module: starting one costs seconds."""
    with engine(n_workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def serial():
    """The 3 x 2 grid walked in this process from its middle speed: the reference every execution must equal."""
    return run_sweep(None, WALK, GRID, [(1, 0)], log=None)


def _same_gaits(a, b) -> None:
    assert sorted(a.points) == sorted(b.points)
    for point, entry in a.points.items():
        other = b.points[point]
        assert entry.solved and other.solved, (entry.reason, other.reason)
        for attribute in ATTRIBUTES:
            np.testing.assert_array_equal(getattr(entry.gait, attribute), getattr(other.gait, attribute))


# ------------------------------------------------------------------------------------------------ the graph
def test_every_point_warm_starts_from_a_neighbour_one_step_nearer_its_seed():
    tasks = grid_graph((5, 3), [(2, 0)])
    assert tasks[0].point == (2, 0) and tasks[0].parent is None
    seen = set()
    for task in tasks:
        assert task.parent is None or task.parent in seen  # parents first
        seen.add(task.point)
        if task.parent is not None:
            assert sum(abs(i - j) for i, j in zip(task.point, task.parent, strict=True)) == 1
            assert task.depth == abs(task.point[0] - 2) + task.point[1]
    by_point = {t.point: t for t in tasks}
    # the spine runs along speed at the seed's period; every other period branches off its own speed
    assert by_point[(4, 0)].parent == (3, 0) and by_point[(4, 2)].parent == (4, 1) and by_point[(4, 1)].parent == (4, 0)
    assert critical_path(tasks) == 2 + 2 + 1
    assert len(seen) == 15


def test_seeds_spread_along_the_first_axis_cut_the_critical_path():
    one = grid_graph((12,), spread_seeds((12,), 1))
    three = grid_graph((12,), spread_seeds((12,), 3))
    assert spread_seeds((12,), 3) == [(1,), (5,), (9,)]
    assert critical_path(one) == 7 and critical_path(three) == 3
    assert sum(t.parent is None for t in three) == 3
    assert spread_seeds((4, 12), 2, along=1) == [(1, 2), (1, 8)]  # the other axes at their middle


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("speed", "expected KEY=START:STOP:STEP"),
        ("speed=1:0:0.1", "STOP at least START"),
        ("speed=0:1:0", "STEP must be positive"),
        ("speed=0:1000:0.1", "more than 1000"),
        ("speed=a,b", "not numbers"),
        ("speed=0.3,0.3", "repeated"),
        ("speed=0:inf:0.1", "must be finite"),
        ("speed=nan:1:0.1", "must be finite"),
    ],
)
def test_a_bad_axis_is_named(text: str, message: str):
    with pytest.raises(GridError, match=message):
        parse_axis(text)


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        (["speed=0.3,0.3001"], "speed 0.3001 and 0.3 are the same gait (v0_300)"),
        (["speed=0,0.3"], "speed 0 is not a gait"),
        (["speed=-0.3,0.3"], "finite and positive"),
        (["speed=0.3,0.4", "speeds.0=0.5,0.6"], "the sweep's speeds are its speed axis"),
    ],
)
def test_a_speed_axis_is_checked_as_speeds_are(grid: list[str], message: str):
    with pytest.raises(GridError, match=re.escape(message)):
        check_axes([parse_axis(text) for text in grid])


def test_a_seed_names_each_axis_once():
    axes = [parse_axis("speed=0.3,0.4")]
    with pytest.raises(GridError, match="speed is given twice"):
        parse_seed("speed=0.3,speed=0.4", axes)


def test_a_sweep_names_its_bad_problem_and_output_before_any_cluster(tmp_path: Path, monkeypatch, capsys):
    """A missing problem file is said at once, not after trying to reach the --scheduler given; the working
    directory as the output is refused before any solve (a rename cannot replace it)."""
    began = time.monotonic()
    argv = ["sweep", str(WALK.with_name("nope.yaml")), "--grid", "speed=0.3,0.4", "-o", str(tmp_path / "o")]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "nope.yaml" in capsys.readouterr().err and time.monotonic() - began < 10
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(WALK), "--grid", "speed=0.3,0.4", "-o", "."]) == 2
    assert "the working directory or a folder above it" in capsys.readouterr().err


def test_axes_and_seeds_parse_to_values_and_points():
    assert parse_axis("speed=0.15:0.45:0.1").values == (0.15, 0.25, 0.35, 0.45)
    assert parse_axis("domains.0.duration.1=0.6,0.7").key == "domains.0.duration.1"
    assert parse_seed("period=0.44", GRID) == (0, 1)
    with pytest.raises(GridError, match="friction is not an axis"):
        parse_seed("friction=0.5", GRID)


def test_a_variant_is_the_problem_file_with_its_keys_set():
    config = variant_problem(WALK, GRID, (0.45,))
    assert config.period == 0.45 and "with period=0.45" in config.text
    bound = variant_problem(WALK, [GRID[0], Axis("domains.0.duration.1", (0.6,))], (0.6,))
    assert bound.system.domains[0].duration == (0.25, 0.6)
    with pytest.raises(GridError, match=r"has no item domains\.3"):
        variant_problem(WALK, [GRID[0], Axis("domains.3.duration", (0.6,))], (0.6,))
    with pytest.raises(ConfigError, match="period"):  # the file's own check names the key
        variant_problem(WALK, GRID, (5.0,))


# ------------------------------------------------------------------------------------------------ execution
def test_a_sweep_walks_speed_chains_off_a_spine_across_the_other_axes(serial):
    """Whatever the order of --grid, each period is a speed chain of its own (one problem per chain)."""
    for entry in serial.points.values():
        if entry.parent is not None and serial.points[entry.parent].values["speed"] == entry.values["speed"]:
            assert entry.values["speed"] == 0.45  # a step across periods: only at the seed's speed
    assert [a.key for a in serial.axes] == ["period", "speed"]
    assert serial.critical_path == 3


def test_a_cluster_gives_the_gaits_of_this_process_bit_for_bit(client, serial):
    result = run_sweep(client, WALK, GRID, [(1, 0)], log=None)
    _same_gaits(result, serial)
    for entry in result.points.values():  # the period each variant's problem fixes
        assert entry.gait.step_duration == pytest.approx(entry.values["period"], abs=1e-9)


def test_a_one_axis_sweep_from_the_first_speed_is_the_library_solves_chain():
    speeds = [0.35, 0.45, 0.55]
    result = run_sweep(None, WALK, [Axis("speed", tuple(speeds))], [(0,)], log=None)
    _, config, tr = build(WALK)
    report = solve_library(tr, speeds, config.solve.ipopt, log=None)
    for (k,), entry in result.points.items():
        gait = report.gaits[f"v{speeds[k]:.3f}".replace(".", "_")]
        for attribute in ATTRIBUTES:
            np.testing.assert_array_equal(getattr(entry.gait, attribute), getattr(gait, attribute))


class _KillOnAssign:
    """A scheduler plugin that kills, with SIGKILL, the worker a task whose key contains ``label`` is given to, the
    moment the scheduler gives it, ``times`` times: every death lands mid-task, however short the task."""

    name = "kill-on-assign"

    def __init__(self, scheduler, label: str, times: int):
        self.scheduler, self.label, self.times = scheduler, label, times
        self.kills: list[int] = []

    def transition(self, key, start, finish, *args, **kwargs) -> None:
        if finish != "processing" or self.label not in str(key) or len(self.kills) >= self.times:
            return
        worker = self.scheduler.tasks[key].processing_on
        if worker is not None and worker.pid:
            os.kill(worker.pid, signal.SIGKILL)
            self.kills.append(worker.pid)


def _await_workers(client, n: int) -> None:
    client.wait_for_workers(n, timeout=60)


def test_a_worker_killed_mid_solve_costs_its_task_one_retry_elsewhere(client, serial):
    _await_workers(client, 2)
    scheduler = client.cluster.scheduler
    killer = _KillOnAssign(scheduler, "period=0.4 speed=0.45 ", times=1)  # the seed: every other gait waits for it
    scheduler.add_plugin(killer)
    try:
        result = run_sweep(client, WALK, GRID, [(1, 0)], log=None)
    finally:
        scheduler.remove_plugin(name=killer.name)
    assert len(killer.kills) == 1
    _same_gaits(result, serial)


def test_a_gait_whose_worker_dies_twice_fails_alone_and_nothing_is_written(client, tmp_path: Path):
    _await_workers(client, 2)
    axes = [Axis("speed", (0.35, 0.45, 0.55, 0.65))]
    seeds = spread_seeds((4,), 2)  # two chains: 0.35 -> 0.45 and 0.55 -> 0.65
    scheduler = client.cluster.scheduler  # the local cluster's scheduler runs in this process
    killer = _KillOnAssign(scheduler, "speed=0.55 ", times=2)
    scheduler.add_plugin(killer)
    try:
        result = run_sweep(client, WALK, axes, seeds, log=None)
    finally:
        scheduler.remove_plugin(name=killer.name)
    assert len(killer.kills) == 2
    status = {entry.values["speed"]: (entry.solved, entry.reason) for entry in result.points.values()}
    assert status[0.35][0] and status[0.45][0]
    assert not status[0.55][0] and "KilledWorker" in status[0.55][1]
    assert not status[0.65][0] and "speed=0.55" in status[0.65][1] and "warm-starts from" in status[0.65][1]

    out = tmp_path / "sweep"
    with pytest.raises(SweepError, match=r"2 of 4 gaits failed.*\n  speed=0.55: its worker died"):
        write_sweep(result, out)
    assert list(tmp_path.iterdir()) == []
    write_sweep(result, out, allow_partial=True)
    library = GaitLibrary.open(out / "rabbit_walk.h5")
    assert library.names == ["v0_350", "v0_450"]
    assert set(library.header.failed_gaits) == {"v0_550", "v0_650"}
    summary = load_sweep(out)
    assert [p["status"] for p in summary["points"]].count("failed") == 2


# ------------------------------------------------------------------------------------------------ the command
def test_the_command_writes_a_verified_folder_and_replaces_only_a_sweep(tmp_path: Path, capsys):
    out = tmp_path / "grid"
    argv = ["sweep", str(WALK), "--grid", "speed=0.35:0.55:0.1", "--grid", "period=0.4,0.5", "-o", str(out)]
    assert main([*argv, "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "6 gaits on a grid 2 x 3 (period, speed), 1 seed(s), critical path 3 solves" in printed
    assert re.search(r"^period=0\.5 +0\.550 Solve_Succeeded", printed, re.MULTILINE)
    files = ["rabbit_walk_period0.4.h5", "rabbit_walk_period0.5.h5", "sweep.json"]
    assert sorted(p.name for p in out.iterdir()) == files
    assert main(["verify", str(out / "rabbit_walk_period0.5.h5")]) == 0
    summary = load_sweep(out)
    assert {p["values"]["period"] for p in summary["points"]} == {0.4, 0.5}
    assert all(p["status"] == "solved" and p["objective"] > 0 for p in summary["points"])

    other = tmp_path / "not_a_sweep"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    assert main(["sweep", str(WALK), "--grid", "speed=0.35", "-o", str(other)]) == 2
    assert "is not a sweep folder" in capsys.readouterr().err
    assert (other / "keep.txt").read_text() == "mine"


def test_a_failed_gait_writes_nothing_unless_partial(tmp_path: Path, capsys):
    """IPOPT given 0.1 ms (a key of the problem file as an axis) fails that variant's gaits: exit 2 (an
    error: nothing written) naming each gait and its reason; --allow-partial: exit 1, the rest written."""
    out = tmp_path / "grid"
    grid = ["--grid", "speed=0.35,0.45", "--grid", "solver.ipopt.max_wall_time=100,0.0001"]
    argv = ["sweep", str(WALK), *grid, "-o", str(out), "--workers", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "2 of 4 gaits failed, so no sweep was written" in err
    assert "solver.ipopt.max_wall_time=0.0001 speed=0.35: IPOPT: Maximum_WallTime_Exceeded" in err
    assert list(tmp_path.iterdir()) == []
    assert main([*argv, "--allow-partial"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["rabbit_walk_solver-ipopt-max_wall_time100.h5", "sweep.json"]
    failed = [p for p in load_sweep(out)["points"] if p["status"] == "failed"]
    assert [p["values"]["solver.ipopt.max_wall_time"] for p in failed] == [0.0001, 0.0001]


def test_ctrl_c_stops_a_sweep_leaving_no_file_and_no_process(tmp_path: Path):
    import psutil

    out = tmp_path / "grid"
    grid = ["--grid", "speed=0.15:1.05:0.01", "--grid", "period=0.4,0.45,0.5"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hybridopt.cli", "sweep", str(WALK), *grid, "-o", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rows = 0
    for line in proc.stdout:  # type: ignore[union-attr]
        rows += "Solve_Succeeded" in line
        if rows == 3:
            break
    assert rows == 3, proc.communicate()[1][-2000:]
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert workers
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
    deadline = time.monotonic() + 5
    while any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers)
