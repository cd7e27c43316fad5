"""Ahead-of-time compiled steps (rl_consumer.aot): the compiled method has the eager method's results and state
updates (in place where the method updates in place), sees state changed between calls, keeps its constants,
refuses inputs of another layout, and is compiled once per graph and constants (a second env of the same shape
loads the cached library)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch

from rl_consumer.aot import CompiledStep, Structure


@dataclass
class Pair:
    a: torch.Tensor
    b: torch.Tensor


@dataclass
class Clock:
    t: torch.Tensor


class Stepper:
    """A small stand-in for the env: state on itself and on a held object, a constant, a result it keeps."""

    def __init__(self, scale: float = 2.0) -> None:
        self.x = torch.arange(6, dtype=torch.float64).reshape(3, 2)
        self.count = torch.zeros(3, dtype=torch.long)
        self.clock = Clock(torch.zeros(3, dtype=torch.float64))
        self.scale = torch.tensor([scale, -1.0], dtype=torch.float64)  # constant: compiled in
        self.kept: Pair | None = None

    def step(self, inputs: Pair, u: torch.Tensor) -> tuple[torch.Tensor, dict]:
        self.x = self.x * self.scale + inputs.a * u[:, None]
        self.count = self.count + (u > 0).long()
        self.clock.t = self.clock.t + 0.5
        self.kept = Pair(self.x.sum(1), inputs.b.clone())
        return self.x.norm(dim=1), {"mean": self.x.mean(), "t": self.clock.t.max()}


STATE = ("x", "count", "clock.t")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "inductor"))
    return tmp_path / "inductor" / "rl_consumer_aot"


def _inputs(seed: int) -> tuple[Pair, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    a, b, u = (torch.randn(3, 2, generator=gen, dtype=torch.float64) for _ in range(3))
    return Pair(a, b), u[:, 0]


def test_structure_flattens_and_rebuilds_nested_results():
    value = (torch.ones(2), {"k": torch.zeros(1), "j": Pair(torch.ones(3), torch.zeros(3))}, [Clock(torch.ones(1))])
    s = Structure(value)
    leaves = s.flatten(value)
    assert len(leaves) == 5 and all(isinstance(t, torch.Tensor) for t in leaves)
    rebuilt = s.unflatten([t + 1 for t in leaves])
    assert isinstance(rebuilt[1]["j"], Pair) and list(rebuilt[1]) == ["k", "j"] and isinstance(rebuilt[2], list)
    assert torch.equal(rebuilt[1]["j"].a, torch.full((3,), 2.0)) and torch.equal(rebuilt[2][0].t, torch.full((1,), 2.0))
    with pytest.raises(TypeError, match="tensors in tuples, dicts or dataclasses"):
        Structure((torch.ones(1), "text"))


def test_compiled_step_matches_eager_and_follows_state_changes(cache):
    eager, compiled_owner = Stepper(), Stepper()
    compiled = CompiledStep(compiled_owner, compiled_owner.step, STATE, _inputs(0), "toy")
    assert set(compiled.written) == {"x", "count", "clock.t", "kept"}  # "kept": a result left on the owner
    for seed in range(4):
        if seed == 2:  # state changed from outside between calls: in place, and replaced by a new tensor
            for owner in (eager, compiled_owner):
                owner.x[0] = 10.0
                owner.clock.t = torch.full((3,), 7.0, dtype=torch.float64)
        args = _inputs(seed)
        norm, log = eager.step(*args)
        norm_c, log_c = compiled(*args)
        assert torch.allclose(norm, norm_c) and log.keys() == log_c.keys()
        assert all(torch.allclose(log[k], log_c[k]) for k in log)
        assert torch.allclose(eager.x, compiled_owner.x) and torch.equal(eager.count, compiled_owner.count)
        assert torch.equal(eager.clock.t, compiled_owner.clock.t)
        assert isinstance(compiled_owner.kept, Pair) and torch.allclose(eager.kept.a, compiled_owner.kept.a)
    assert float(compiled_owner.clock.t[0]) == 8.0  # 7 + 0.5 + 0.5

    # what is not state is a constant of the compiled library: a later change does not reach it
    compiled_owner.scale = torch.tensor([100.0, 100.0], dtype=torch.float64)
    before = compiled_owner.x.clone()
    compiled(*_inputs(9))
    pair, u = _inputs(9)
    assert torch.allclose(compiled_owner.x, before * torch.tensor([2.0, -1.0]) + pair.a * u[:, None])

    # an input whose layout differs from the compiled one is refused, not read wrongly
    compiled_owner.x = torch.zeros(2, 3, dtype=torch.float64).t()
    with pytest.raises(RuntimeError, match="stride"):
        compiled(*_inputs(0))


def test_compiled_library_is_cached_per_graph_and_constants(cache):
    first = CompiledStep(owner := Stepper(), owner.step, STATE, _inputs(0), "toy")
    files = sorted(cache.iterdir())
    assert files == [first.package] and not [p for p in cache.iterdir() if p.name.startswith(".")]
    mtime = first.package.stat().st_mtime_ns
    again = CompiledStep(owner := Stepper(), owner.step, STATE, _inputs(1), "toy")
    assert again.package == first.package and first.package.stat().st_mtime_ns == mtime  # loaded, not rebuilt
    other = CompiledStep(owner := Stepper(scale=3.0), owner.step, STATE, _inputs(0), "toy")
    assert other.package != first.package  # another constant: another library


def test_in_place_updates_of_state_happen_in_place(cache):
    class InPlace(Stepper):
        def step(self, inputs: Pair, u: torch.Tensor) -> tuple[torch.Tensor, dict]:
            self.count += 1
            self.clock.t[0] = self.clock.t[0] + u[0]
            return self.x.sum(1) * u, {}

    eager, owner = InPlace(), InPlace()
    compiled = CompiledStep(owner, owner.step, STATE, _inputs(0), "toy")
    count, t = owner.count, owner.clock.t
    for seed in range(3):
        result, result_c = eager.step(*_inputs(seed)), compiled(*_inputs(seed))
        assert torch.allclose(result[0], result_c[0])
    assert owner.count is count and owner.clock.t is t  # the same tensors, updated
    assert torch.equal(owner.count, eager.count) and torch.equal(owner.count, torch.full((3,), 3))
    assert torch.allclose(owner.clock.t, eager.clock.t) and float(owner.clock.t[0]) != 0.0
