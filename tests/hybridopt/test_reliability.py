"""The promises of docs/reliability.md on the optimizer's side (issue 30): a stop request stops a solve
and leaves the old library; workers and the viewer's server die with their parent; the output is checked, locked,
merged into and cleaned up; damaged libraries and pointless arguments are named errors; the viewer listens on
loopback only, and a page needs no server at all."""

from __future__ import annotations

import contextlib
import errno
import io
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hybridopt import gaitlib
from hybridopt.cli import main
from hybridopt.errors import ConfigError
from hybridopt.gaitlib import GaitLibrary, GaitLibraryError, LibraryWriteError, library_lock, write_library
from hybridopt.interrupts import call_interruptibly
from hybridopt.problem import load_problem
from hybridopt.solve import library as solve_library_module
from hybridopt.solve.library import MergeError, solve_problem
from tests import ROOT

WALK = ROOT / "robots" / "rabbit" / "walk.yaml"
WALK_LIBRARY = ROOT / "library" / "rabbit_walk.h5"
G1_LIBRARY = ROOT / "library" / "g1_run.h5"


def _python(code: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _gone(pid: int, within_s: float) -> bool:
    """The process has ended (an unreaped zombie counts: it runs nothing) within ``within_s``."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.05)
    return False


# ------------------------------------------------------------------------------------ 1. interrupts
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stop_request_stops_the_solve_and_leaves_the_old_library(tmp_path: Path, sig: int, code: int):
    """`kill -INT` or `kill -TERM` a few gaits into a long RABBIT continuation: exit 130 / 143 within seconds, the
    old library byte for byte as it was, nothing else left in the directory, the local cluster's workers gone."""
    out = tmp_path / "prev.h5"
    shutil.copy(WALK_LIBRARY, out)
    before = out.read_bytes()
    speeds = [f"{s:.3f}" for s in np.arange(0.15, 1.05, 0.005)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hybridopt.cli", "solve", str(WALK), "-o", str(out), "--speeds", *speeds],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rows = 0
    for line in proc.stdout:  # type: ignore[union-attr]
        rows += "Solve_Succeeded" in line
        if rows == 3:  # the continuation is well under way (mostly inside IPOPT)
            break
    assert rows == 3, proc.communicate()[1][-2000:]
    import psutil

    workers = psutil.Process(proc.pid).children(recursive=True)  # the local cluster's worker processes
    assert workers
    proc.send_signal(sig)
    began = time.monotonic()
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert time.monotonic() - began < 10.0
    assert proc.returncode == code, err[-2000:]
    assert ("interrupted" if sig == signal.SIGINT else "terminated") in err and "Traceback" not in err
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prev.h5"]  # no temporary file, no lock file
    assert all(_gone(w.pid, 5.0) for w in workers)  # the cluster was closed: no process left behind


def _slow_nlp():
    import casadi as ca

    n = 2000
    x = ca.SX.sym("x", n)
    f = 100 * ca.sumsqr(x[1:] - x[:-1] ** 2) + ca.sumsqr(1 - x[:-1])
    g = ca.vertcat(*[x[i] ** 2 + x[i + 1] ** 2 for i in range(0, n - 1, 2)])
    options = {"max_iter": 100000, "tol": 1e-30, "hessian_approximation": "limited-memory", "print_level": 0}
    solver = ca.nlpsol("slow", "ipopt", {"x": x, "f": f, "g": g}, {"ipopt": options, "print_time": False})
    return solver, np.random.default_rng(0).uniform(0, 3, n)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ipopt_swallowing_a_signal_is_raised_as_the_stop_it_was(sig: int):
    """IPOPT (through CasADi) turns a signal into the status NonIpopt_Exception_Thrown and returns: the signal's
    own handler is run once the solve returns, so a Ctrl-C is a KeyboardInterrupt, a SIGTERM the handler's
    exception, within an iteration of IPOPT."""
    solver, x0 = _slow_nlp()

    class Stop(BaseException):
        pass

    def stop(*_):
        raise Stop

    # Python's own SIGINT handler, as an interactive session has it: a test run started in the background by a
    # non-interactive shell inherits SIGINT ignored, and an ignored signal is rightly left alone
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    previous_term = signal.signal(signal.SIGTERM, stop) if sig == signal.SIGTERM else None
    timer = threading.Timer(0.5, os.kill, (os.getpid(), sig))
    began = time.monotonic()
    try:
        timer.start()
        with pytest.raises(KeyboardInterrupt if sig == signal.SIGINT else Stop):
            call_interruptibly(solver, x0=x0, lbg=1, ubg=4)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored
        assert sig == signal.SIGINT or signal.getsignal(signal.SIGTERM) is stop
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous_int)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
    assert time.monotonic() - began < 5.0
    assert solver.stats()["return_status"] == "NonIpopt_Exception_Thrown"  # what IPOPT alone would have reported


# ------------------------------------------------------------------------------------ 4. workers die with parent
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_local_cluster_workers_die_with_their_parent_mid_solve(sig: int):
    """A parent killed however it dies (SIGKILL runs no cleanup at all, nor does an unhandled SIGTERM) takes the
    workers of the local cluster it started with it, while they are inside an IPOPT solve."""
    parent = _python(
        """
        import os, time
        import casadi as ca
        import numpy as np
        from hybridopt.solve.cluster import engine

        def spin():  # IPOPT on a problem it never finishes: the worker sits in CasADi's C code
            n = 2000
            x = ca.SX.sym("x", n)
            f = 100 * ca.sumsqr(x[1:] - x[:-1] ** 2) + ca.sumsqr(1 - x[:-1])
            options = {"max_iter": 10**8, "tol": 1e-30, "hessian_approximation": "limited-memory", "print_level": 0,
                       "sb": "yes"}
            solver = ca.nlpsol("slow", "ipopt", {"x": x, "f": f}, {"ipopt": options, "print_time": False})
            solver(x0=np.random.default_rng(0).uniform(0, 3, n))

        with engine(n_workers=2) as client:
            workers = client.run(os.getpid)
            futures = [client.submit(spin, pure=False, workers=[w]) for w in workers]
            time.sleep(3)
            print("workers", *workers.values(), flush=True)
            time.sleep(120)
        """
    )
    try:
        line = next((line for line in parent.stdout if line.startswith("workers")), "")  # type: ignore[union-attr]
        children = [int(pid) for pid in line.split()[1:]]
        assert len(children) == 2, parent.stderr.read()  # type: ignore[union-attr]
        assert not any(_gone(pid, 0.2) for pid in children)
        parent.send_signal(sig)
        parent.wait(timeout=10)
        assert all(_gone(pid, 10.0) for pid in children)
    finally:
        parent.kill()
        parent.wait()


# ------------------------------------------------------------------------------------ 5. output checked first
@pytest.fixture
def no_build(monkeypatch):
    """A solve that reaches the NLP build fails the test: errors about the output must come before it."""

    def refuse(*args, **kwargs):
        raise AssertionError("the NLP was built before the output was checked")

    monkeypatch.setattr(solve_library_module, "GaitTranscription", refuse)


def test_an_unwritable_output_is_an_error_before_the_build(tmp_path: Path, capsys, no_build, monkeypatch):
    cases = {
        str(tmp_path): "is a directory",
        str(tmp_path / "missing" / "out.h5"): "does not exist",
    }
    for output, message in cases.items():
        assert main(["solve", str(WALK), "-o", output, "--speeds", "0.5"]) == 2
        err = capsys.readouterr().err
        assert message in err and output in err and "Traceback" not in err
    real_open = os.open

    def read_only(path, flags, *args):  # a read-only file system, even to root
        if str(path).endswith(".lock"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(gaitlib.os, "open", read_only)
    assert main(["solve", str(WALK), "-o", str(tmp_path / "out.h5"), "--speeds", "0.5"]) == 2
    assert "Read-only file system" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------ 6. damaged libraries
def test_damaged_bytes_inside_a_library_are_a_named_error(tmp_path: Path, capsys):
    """The issue's probe (200 kB of noise at offset 700000 of the G1 library), then noise at other places of the
    RABBIT library: GaitLibraryError every time it is not readable, and `verify` says so in one line."""
    bad = tmp_path / "g1_run.h5"
    data = bytearray(G1_LIBRARY.read_bytes())
    data[700_000:900_000] = np.random.default_rng(0).bytes(200_000)
    bad.write_bytes(bytes(data))
    with pytest.raises(GaitLibraryError, match=re.escape(str(bad))):
        GaitLibrary.open(bad)
    assert main(["verify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hybridopt: error: {bad}") and len(err.strip().splitlines()) == 1
    rng = np.random.default_rng(1)
    original = WALK_LIBRARY.read_bytes()
    for _ in range(60):
        start, length = int(rng.integers(0, len(original))), int(rng.integers(1, 5000))
        damaged = bytearray(original)
        damaged[start : start + length] = rng.bytes(len(damaged[start : start + length]))
        bad.write_bytes(bytes(damaged))
        with contextlib.suppress(GaitLibraryError):  # noise inside the arrays' values may still be a library
            GaitLibrary.open(bad)


def _edited_copy(tmp_path: Path, name: str, edit) -> Path:
    import h5py

    path = tmp_path / name
    shutil.copy(WALK_LIBRARY, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _touched(path: Path) -> Path:
    path.write_text("a file, not a folder")
    return path


def _narrow_q(f) -> None:
    q = f["gaits/v0_150/q"][:, :3]
    del f["gaits/v0_150/q"]
    f["gaits/v0_150/q"] = q


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        # the damaged gait is named, not the healthy ones after it
        (lambda d: ["inspect", str(_edited_copy(d, "q.h5", _narrow_q))], "gait 'v0_150', array q: shape (26, 3)"),
        # the stored problem is the library's attribute, not a file beside the robot
        (
            lambda d: [
                "plot",
                str(_edited_copy(d, "p.h5", lambda f: f.attrs.update(problem_yaml="a: [x"))),
                "-o",
                str(d / "x.png"),
            ],
            "(its stored problem_yaml): <top level>: not valid YAML",
        ),
        # a robot name from a header is a name, not a path to follow
        (
            lambda d: ["verify", str(_edited_copy(d, "r.h5", lambda f: f.attrs.update(robot="../../etc")))],
            "robot name '../../etc' (from the library's header): expected a plain name",
        ),
        (lambda d: ["plot", str(WALK_LIBRARY), "--speed", "99", "-o", str(d / "x.png")], "speed 99 m/s is outside"),
        (lambda d: ["plot", str(WALK_LIBRARY), "--speed", "nan", "-o", str(d / "x.png")], "speed nan m/s is outside"),
        (
            lambda d: ["export", str(G1_LIBRARY), "-o", str(d / "x"), "--robot", str(WALK.parent / "robot.yaml")],
            "a library of robot 'g1', whose joints 'rabbit'",
        ),
        (lambda d: ["export", str(WALK_LIBRARY), "-o", str(_touched(d / "notes.txt"))], "File exists"),
    ],
)
def test_library_commands_name_what_is_wrong_in_one_line(tmp_path: Path, argv, message: str, capsys):
    assert main(argv(tmp_path)) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


# ------------------------------------------------------------------------------------ 7. partial re-solves merge
def test_a_partial_solve_merges_into_the_library_unless_replace(tmp_path: Path, capsys):
    out = tmp_path / "walk.h5"
    shutil.copy(WALK_LIBRARY, out)
    shipped = GaitLibrary.open(WALK_LIBRARY)
    assert main(["solve", str(WALK), "-o", str(out), "--speeds", "0.45", "--start-from", str(out)]) == 0
    assert "10 gaits: 1 solved, 9 kept from the file" in capsys.readouterr().out
    merged = GaitLibrary.open(out)
    assert merged.names == shipped.names
    np.testing.assert_array_equal(merged.gait("v0_150").q, shipped.gait("v0_150").q)  # kept as they were
    assert merged.gait("v0_450").data.solver_status == "Solve_Succeeded"
    assert main(["solve", str(WALK), "-o", str(out), "--speeds", "0.45", "--start-from", str(out), "--replace"]) == 0
    assert GaitLibrary.open(out).names == ["v0_450"]
    # a library of another problem is not silently mixed with the new gaits
    other = tmp_path / "walk_other.yaml"
    other.write_text(WALK.read_text().replace("robot: robot.yaml", f"robot: {WALK.parent / 'robot.yaml'}"))
    with pytest.raises(MergeError, match=r"another problem \(problem text differ"):
        solve_problem(other, out, speeds=[0.5], log=io.StringIO())
    assert GaitLibrary.open(out).names == ["v0_450"]


# ------------------------------------------------------------------------------------ 8. one writer at a time
def test_a_second_writer_of_the_same_output_fails_naming_the_first(tmp_path: Path, capsys, no_build):
    out = tmp_path / "walk.h5"
    holder = _python(
        f"""
        import sys, time
        from hybridopt.gaitlib import library_lock
        with library_lock({str(out)!r}):
            print("held", flush=True)
            sys.stdin.readline()
        """,
        stdin=subprocess.PIPE,
    )
    try:
        assert holder.stdout.readline().strip() == "held"  # type: ignore[union-attr]
        assert main(["solve", str(WALK), "-o", str(out), "--speeds", "0.5"]) == 2
        err = capsys.readouterr().err
        assert f"{out} is being written by another process (pid {holder.pid}" in err
        lib = GaitLibrary.open(WALK_LIBRARY)
        gaits = {name: lib.gait(name).data for name in lib.names}
        with pytest.raises(LibraryWriteError, match=f"pid {holder.pid}"):
            write_library(out, lib.header, gaits)
    finally:
        holder.communicate("\n", timeout=10)
    assert not out.exists() and not gaitlib.lock_path(out).exists()  # the holder removed its lock file
    with library_lock(out), library_lock(out):  # re-entrant in one process, free again once released
        write_library(out, lib.header, gaits)
    assert len(GaitLibrary.open(out)) == len(lib) and not gaitlib.lock_path(out).exists()


# ------------------------------------------------------------------------------------ 9. leftovers
def test_a_write_removes_the_temporary_files_killed_writes_left(tmp_path: Path):
    out = tmp_path / "walk.h5"
    stale = [tmp_path / ".walk.h5.k3j_9x2a.tmp", tmp_path / ".walk.h5.0abcdefg.tmp"]
    others = [tmp_path / ".other.h5.k3j_9x2a.tmp", tmp_path / ".walk.h5.notours.tmp", tmp_path / "walk.h5.tmp"]
    for path in (*stale, *others):
        path.write_bytes(b"half a library")
    lib = GaitLibrary.open(WALK_LIBRARY)
    write_library(out, lib.header, {name: lib.gait(name).data for name in lib.names})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["walk.h5", *(p.name for p in others)])


def test_a_killed_write_leaves_a_temporary_file_that_the_next_write_removes(tmp_path: Path):
    out = tmp_path / "walk.h5"
    writer = _python(
        f"""
        import os
        from hybridopt import gaitlib
        lib = gaitlib.GaitLibrary.open({str(WALK_LIBRARY)!r})
        def killed(*args):  # SIGKILL while the temporary file is being filled
            os.kill(os.getpid(), 9)
        gaitlib._write_gait = killed
        gaitlib.write_library({str(out)!r}, lib.header, {{n: lib.gait(n).data for n in lib.names}})
        """
    )
    writer.communicate(timeout=60)
    assert writer.returncode == -signal.SIGKILL
    (left,) = [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]
    lib = GaitLibrary.open(WALK_LIBRARY)
    write_library(out, lib.header, {name: lib.gait(name).data for name in lib.names})
    assert not left.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["walk.h5"]


# ------------------------------------------------------------------------------------ 10. vacuous checks
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["model", "robots/rabbit/robot.yaml", "--samples", "-5"], "argument --samples: expected at least 1, got -5"),
        (["model", "robots/rabbit/robot.yaml", "--samples", "0"], "argument --samples: expected at least 1, got 0"),
        (["diagnose", str(WALK), str(WALK_LIBRARY), "--tol", "-1"], "argument --tol: expected a finite number > 0"),
        (["diagnose", str(WALK), str(WALK_LIBRARY), "--tol", "2"], "argument --tol: expected a number between 0"),
        (["view", str(WALK_LIBRARY), "--fps", "0"], "argument --fps: expected a finite number > 0, got 0"),
        (["view", str(WALK_LIBRARY), "--steps", "0"], "argument --steps: expected at least 1, got 0"),
        (["plot", str(WALK_LIBRARY), "-o", "x.png", "--dpi", "0"], "argument --dpi: expected at least 1"),
    ],
)
def test_arguments_that_would_check_nothing_are_refused(argv: list[str], message: str, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("speeds", "message"),
    [
        (["-0.5"], "finite and positive"),
        (["0"], "speed 0 is not a gait"),
        (["0.5", "0.5"], "speed 0.5 is given twice"),
        (["0.4501", "0.4502"], "speed 0.4502 and 0.4501 are the same gait (v0_450)"),
        (["nan"], "finite and positive"),
        (["1e308"], "at most 40 m/s, got 1e+308"),
    ],
)
def test_bad_speeds_on_the_command_line_are_refused_before_the_build(speeds, message, capsys, no_build, tmp_path):
    assert main(["solve", str(WALK), "-o", str(tmp_path / "x.h5"), "--speeds", *speeds]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("speeds", "message"),
    [
        ("[0.5, -0.5]", "finite and positive (m/s), got -0.5"),
        ("[0.0, 0.5]", "speed 0 is not a gait"),
        ("[0.5, 0.6, 0.5]", "speed 0.5 is given twice"),
        ("[]", "at least one speed is required"),
    ],
)
def test_bad_speeds_in_a_problem_file_are_a_config_error(tmp_path: Path, speeds: str, message: str):
    text = WALK.read_text().replace("robot: robot.yaml", f"robot: {WALK.parent / 'robot.yaml'}")
    text = re.sub(r"^speeds: .*$", f"speeds: {speeds}", text, flags=re.MULTILINE)
    problem = tmp_path / "walk.yaml"
    problem.write_text(text)
    with pytest.raises(ConfigError, match=rf"walk\.yaml: speeds: .*{re.escape(message)}"):
        load_problem(problem)


def test_a_standing_problem_keeps_its_single_zero_speed():
    stand = load_problem(ROOT / "robots" / "g1" / "stand.yaml")
    assert stand.speeds == (0.0,) and not stand.system.mirror


# ------------------------------------------------------------------------------------ 3. the meshcat viewer
def _listening(pid: int) -> set[tuple[str, int]]:
    import psutil

    return {(c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections("inet") if c.status == "LISTEN"}


def test_the_viewer_listens_on_loopback_unless_asked_and_dies_with_its_parent():
    from hybridopt.viz.context import open_context
    from hybridopt.viz.meshcat_view import GaitViewer

    robot = open_context(ROOT / "library" / "rabbit_run.h5").robot
    with GaitViewer(robot) as viewer:
        assert viewer.server_proc is not None
        ports = _listening(viewer.server_proc.pid)
        assert ports and {ip for ip, _ in ports} == {"127.0.0.1"}
        assert viewer.url.startswith("http://127.0.0.1:")
    with GaitViewer(robot, host="0.0.0.0") as viewer:
        ips = {ip for ip, _ in _listening(viewer.server_proc.pid)}
        assert ips == {"0.0.0.0", "127.0.0.1"}  # the page on every interface, the command socket on loopback
    # `hybridopt view` killed with SIGKILL (no cleanup runs): its server goes with it
    parent = _python(
        f"""
        import time
        from hybridopt.viz.context import open_context
        from hybridopt.viz.meshcat_view import GaitViewer
        viewer = GaitViewer(open_context({str(ROOT / "library" / "rabbit_run.h5")!r}).robot)
        print("server", viewer.server_proc.pid, flush=True)
        time.sleep(120)
        """
    )
    try:
        line = next(line for line in parent.stdout if line.startswith("server"))  # type: ignore[union-attr]
        server = int(line.split()[1])
        parent.kill()
        parent.wait(timeout=10)
        assert _gone(server, 10.0)
    finally:
        parent.kill()
        parent.wait()


def test_view_html_starts_no_server(tmp_path: Path, monkeypatch, capsys):
    import subprocess as sp

    def no_process(*args, **kwargs):
        raise AssertionError(f"a process was started: {args}")

    monkeypatch.setattr(sp, "Popen", no_process)
    out = tmp_path / "run.html"
    assert main(["view", str(ROOT / "library" / "rabbit_run.h5"), "--speed", "1.6", "--html", str(out)]) == 0
    assert "MeshCat.Viewer" in out.read_text() and f"wrote {out}" in capsys.readouterr().out


# ------------------------------------------------------------------------------------ 12. the video test in CI
def test_ci_installs_what_the_video_test_needs_and_makes_it_run():
    """.ci/run installs OSMesa before the README's install step and tells the tests they run in CI, where the
    video test then runs (or fails) instead of skipping."""
    script = (ROOT / ".ci" / "run").read_text()
    install = script.index('bash -euo pipefail -c "$install_cmd"')
    apt = script.index("apt-get install -y -qq libosmesa6")
    assert script.index("apt-get update") < apt < install
    assert script.index("export HYBRIDOPT_CI=1") < install
    video_test = (ROOT / "tests" / "rl_consumer" / "test_train.py").read_text()
    assert 'not os.environ.get("HYBRIDOPT_CI")' in video_test
