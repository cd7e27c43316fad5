"""The promises of docs/reliability.md on the trainer's side (issue 30): a checkpoint that would run code
is refused unread; train.py leaves no run directory when it cannot start; bad arguments and foreign libraries are
one named line, exit 2, before anything is built."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path

import pytest
import torch

from rl_consumer import play as play_module
from rl_consumer import train as train_module
from rl_consumer.checkpoint import CheckpointError, load_checkpoint
from rl_consumer.config import REPO_ROOT, TrainConfig, to_dict
from rl_consumer.synthetic import cached_synthetic_library


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    return cached_synthetic_library(tmp_path_factory.getbasetemp())


@pytest.fixture
def no_env(monkeypatch):
    """Building an env fails the test: what is checked must be checked before."""

    def refuse(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(train_module, "G1RunEnv", refuse)
    monkeypatch.setattr(play_module, "G1RunEnv", refuse)


class _MakesADirectory:
    """What a crafted checkpoint pickles: unpickling it calls os.makedirs(target)."""

    def __init__(self, target: Path):
        self.target = str(target)

    def __reduce__(self):
        return (os.makedirs, (self.target,))


def _checkpoint_like_ours() -> dict:
    """What OnPolicyRunner.save writes: state dicts, the optimizer's state, the iteration, rsl-rl's infos."""
    actor = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ELU(), torch.nn.Linear(4, 2))
    optimizer = torch.optim.Adam(actor.parameters(), lr=1e-3)
    actor(torch.randn(5, 3)).sum().backward()
    optimizer.step()
    return {
        "actor_state_dict": actor.state_dict(),
        "critic_state_dict": OrderedDict(weight=torch.randn(2, 2)),
        "optimizer_state_dict": optimizer.state_dict(),
        "iter": 6,
        "infos": None,
    }


def _run_dir(tmp_path: Path, library: Path, checkpoint: dict | object) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    cfg = TrainConfig()
    cfg.env.library = str(library)
    (run / "config.json").write_text(json.dumps(to_dict(cfg)))
    torch.save(checkpoint, run / "model_6.pt")
    return run


def test_our_checkpoints_load_with_weights_only(tmp_path: Path):
    saved = _checkpoint_like_ours()
    torch.save(saved, tmp_path / "model_6.pt")
    loaded = load_checkpoint(tmp_path / "model_6.pt")
    assert loaded["iter"] == 6 and loaded["infos"] is None
    for key, value in saved["actor_state_dict"].items():
        assert torch.equal(loaded["actor_state_dict"][key], value)
    assert loaded["optimizer_state_dict"]["param_groups"] == saved["optimizer_state_dict"]["param_groups"]


def test_a_crafted_checkpoint_is_refused_unread(tmp_path: Path, library: Path, no_env, capsys):
    """model_6.pt pickles os.makedirs: neither play.py nor train.py --resume creates the folder; each names the
    file and what it holds."""
    target = tmp_path / "pwned"
    run = _run_dir(tmp_path, library, {**_checkpoint_like_ours(), "infos": _MakesADirectory(target)})
    raw = tmp_path / "raw.pt"  # plain pickles rather than torch's zip format
    raw.write_bytes(pickle.dumps(_MakesADirectory(target), protocol=2))
    with pytest.raises(CheckpointError, match=r"model_6\.pt: refused to load: .*unsupported GLOBAL os\.makedirs"):
        load_checkpoint(run / "model_6.pt")
    with pytest.raises(CheckpointError, match=r"raw\.pt: refused to load: .*makedirs"):
        load_checkpoint(raw)
    raw.write_bytes(pickle.dumps(_MakesADirectory(target)))
    with pytest.raises(CheckpointError, match=r"raw\.pt: refused to load"):
        load_checkpoint(raw)
    with pytest.raises(CheckpointError, match="refused to load"):
        play_module.play(run, speeds=[2.0], duration_s=1.0)
    cfg = TrainConfig()
    cfg.env.library, cfg.log_dir = str(library), str(tmp_path / "logs")
    with pytest.raises(CheckpointError, match="refused to load"):
        train_module.train(cfg, resume=str(run / "model_6.pt"))
    with pytest.raises(SystemExit) as exit_:
        play_module.main([str(run)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"play.py: error: {run / 'model_6.pt'}: refused to load") and len(err.splitlines()) == 1
    assert not target.exists() and not (tmp_path / "logs").exists()


def test_the_crafted_checkpoint_cli_probe(tmp_path: Path, library: Path):
    """The issue's probe as a user runs it: `python rl_consumer/play.py RUN` with the crafted model_6.pt."""
    target = tmp_path / "pwned"
    run = _run_dir(tmp_path, library, {**_checkpoint_like_ours(), "infos": _MakesADirectory(target)})
    done = subprocess.run(
        [sys.executable, "rl_consumer/play.py", str(run)], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 2 and "refused to load" in done.stderr and "Traceback" not in done.stderr
    assert not target.exists()


def test_train_makes_its_run_directory_only_once_the_env_is_built(tmp_path: Path, library: Path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("the env could not be built")

    monkeypatch.setattr(train_module, "G1RunEnv", broken)
    cfg = TrainConfig()
    cfg.env.library, cfg.log_dir = str(library), str(tmp_path / "logs")
    with pytest.raises(RuntimeError, match="could not be built"):
        train_module.train(cfg)
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--iterations", "-3"], "argument --iterations: expected at least 1, got -3"),
        (["--num-envs", "0"], "argument --num-envs: expected at least 1, got 0"),
        (["--steps-per-env", "0"], "argument --steps-per-env: expected at least 1, got 0"),
        (["--save-interval", "0"], "argument --save-interval: expected at least 1, got 0"),
        (["--hidden-dims", "64", "0"], "argument --hidden-dims: expected layer widths of at least 1, got 0"),
        (
            ["--library", "library/rabbit_walk.h5"],
            "library/rabbit_walk.h5 is a gait library for robot 'rabbit'; this trainer needs 'g1'",
        ),
        (["--library", "no/such.h5"], "no/such.h5: no such gait library file"),
    ],
)
def test_train_arguments_are_checked_before_anything_is_built(argv, message, no_env, capsys, monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    with pytest.raises(SystemExit) as exit_:
        train_module.main(argv)
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip() == f"train.py: error: {message}"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--duration", "0"], "argument --duration: expected a duration > 0 s, got 0.0"),
        (["--envs-per-speed", "0"], "argument --envs-per-speed: expected at least 1, got 0"),
        (["--push", "-1"], "argument --push: expected 0 (no pushes) or more m/s, got -1.0"),
        (["--speeds", "2.0", "-1"], "argument --speeds: expected speeds > 0 m/s, got -1.0"),
        (["--speeds", "10"], "speed 10.0 m/s is outside the library's range"),
        (["--library", "library/rabbit_walk.h5"], "is a gait library for robot 'rabbit'; this trainer needs 'g1'"),
        (["--eval", "--seconds", "0"], "argument --seconds: expected a duration > 0 s, got 0.0"),
        (["--eval", "--episodes-per-speed", "0"], "argument --episodes-per-speed: expected at least 1, got 0"),
        (["--eval", "--record", "rollout.txt"], "--record rollout.txt: a rollout is written as .npz"),
        (["--eval", "--record", "/dev/null/r.npz"], "/dev/null is not a directory"),
        (["--eval", "--seconds", "1.01"], "--seconds 1.01: expected a whole number of policy steps of 0.02 s"),
        (["--eval", "--seconds", "0.005"], "--seconds 0.005: expected a whole number of policy steps"),
    ],
)
def test_play_arguments_are_checked_before_anything_is_built(tmp_path, library, argv, message, no_env, capsys):
    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    with pytest.raises(SystemExit) as exit_:
        play_module.main([str(run), *[str(REPO_ROOT / a) if a.startswith("library/") else a for a in argv]])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("play.py: error: ") and message in err and len(err.splitlines()) == 1


def test_a_checkpoint_that_is_no_torch_file_is_named_as_such(tmp_path: Path):
    for name, content in (("text.pt", b"hello world"), ("noise.pt", bytes(range(7, 255)))):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(CheckpointError, match=rf"{name}: not a torch checkpoint"):
            load_checkpoint(tmp_path / name)


def test_only_numbered_checkpoints_are_the_runs(tmp_path: Path, library: Path):
    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    torch.save(_checkpoint_like_ours(), run / "model_best.pt")
    (run / ".model_9.pt.partial").write_bytes(b"cut off")
    assert train_module.latest_checkpoint(run) == run / "model_6.pt"
    with pytest.raises(FileNotFoundError, match="no such run directory"):
        train_module.latest_checkpoint(tmp_path / "nowhere")


def test_a_checkpoint_is_written_whole_or_not_at_all(tmp_path: Path, monkeypatch):
    """A save interrupted inside torch.save (a Ctrl-C, a full disk) leaves no cut-off model_<it>.pt for resume,
    play and ship to pick as the newest, and no temporary file."""
    from rl_consumer.distributed import DistributedRunner

    runner = DistributedRunner.__new__(DistributedRunner)  # save needs only alg, the iteration and the logger
    runner.alg = type("Alg", (), {"save": lambda self: _checkpoint_like_ours()})()
    runner.current_learning_iteration = 7
    runner.logger = type("Logger", (), {"save_model": lambda self, path, it: None})()
    runner.save(str(tmp_path / "model_7.pt"))
    assert load_checkpoint(tmp_path / "model_7.pt")["iter"] == 7

    def interrupted(obj, path, *args, **kwargs):
        Path(path).write_bytes(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.save(str(tmp_path / "model_8.pt"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model_7.pt"]


@pytest.mark.parametrize(
    ("extra", "flags"),
    [
        (["--num-envs", "2"], "--num-envs"),
        (["--seed", "0", "--recipe", "paper"], "--recipe, --seed"),  # given, even at their defaults
        (["--library", "library/g1_run.h5"], "--library"),  # not the run's library
    ],
)
def test_resume_refuses_the_flags_it_would_not_apply(tmp_path, library, extra, flags, no_env, capsys, monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    with pytest.raises(SystemExit) as exit_:
        train_module.main(["--resume", str(run), *extra])
    assert exit_.value.code == 2
    expected = f"train.py: error: {flags}: a resumed run keeps its own (config.json); start a new run to change it"
    assert capsys.readouterr().err.strip() == expected


def test_resume_takes_the_runs_own_library_and_the_machines_settings(tmp_path, library):
    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    args = train_module.parse_args(["--resume", str(run), "--library", str(library), "--no-compile", "--threads", "2"])
    cfg, _ = train_module.resume_config(run, args)
    assert train_module.refused_on_resume(cfg, args) == []
    assert not cfg.env.sim.compile and cfg.env.sim.num_threads == 2


def test_resuming_a_shipped_policy_writes_a_new_run(tmp_path, library):
    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    args = train_module.parse_args(["--library", str(library), "--resume", str(run)])
    cfg, checkpoint = train_module.resume_config(run, args)
    assert train_module.resume_log_dir(checkpoint, cfg, args) == run  # a run continues in its own directory
    (run / "training.md").write_text("shipped")
    new = train_module.resume_log_dir(checkpoint, cfg, args)
    assert new != run and new.parent == Path(args.log_dir)


def test_a_log_dir_that_is_a_file_is_refused_first(tmp_path, library, no_env, capsys):
    (tmp_path / "afile").write_text("")
    with pytest.raises(SystemExit) as exit_:
        train_module.main(["--library", str(library), "--log-dir", str(tmp_path / "afile")])
    assert exit_.value.code == 2 and "exists and is not a directory" in capsys.readouterr().err


def test_ship_refuses_its_own_run_directory_and_an_existing_policy(tmp_path, library, capsys):
    from rl_consumer import ship as ship_module

    run = _run_dir(tmp_path, library, _checkpoint_like_ours())
    before = sorted(p.name for p in run.iterdir())
    existing = tmp_path / "policy"
    existing.mkdir()
    (existing / "model_1.pt").write_bytes(b"an earlier policy")
    for out, message in ((run, "must not hold one another"), (existing, "exists; pass --replace")):
        with pytest.raises(SystemExit) as exit_:
            ship_module.main([str(run), str(out)])
        assert exit_.value.code == 2 and message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ship_module.main([str(tmp_path / "nowhere"), str(tmp_path / "new")])
    assert "no such run directory" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == before
    assert (existing / "model_1.pt").read_bytes() == b"an earlier policy"
    assert not (tmp_path / "new").exists()
