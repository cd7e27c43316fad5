"""Ahead-of-time compiled steps (rl_consumer.aot): the compiled function has the eager function's results, hands
an argument it passes through back as that same tensor, sees state changed between calls, keeps its constants,
refuses inputs of another layout, and is compiled once per graph and constants (a second env of the same shape
loads the cached library)."""

from __future__ import annotations

import dataclasses
import functools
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


@dataclass
class State:
    """A small stand-in for the env's step state: fields the step replaces, one it leaves, a nested one."""

    x: torch.Tensor
    count: torch.Tensor
    untouched: torch.Tensor
    clock: Clock

    @staticmethod
    def initial() -> State:
        return State(
            torch.arange(6, dtype=torch.float64).reshape(3, 2),
            torch.zeros(3, dtype=torch.long),
            torch.ones(3, dtype=torch.float64),
            Clock(torch.zeros(3, dtype=torch.float64)),
        )


def step(scale: torch.Tensor, s: State, inputs: Pair, u: torch.Tensor) -> tuple[State, torch.Tensor, dict]:
    x = s.x * scale + inputs.a * u[:, None]
    s = dataclasses.replace(s, x=x, count=s.count + (u > 0).long(), clock=Clock(s.clock.t + 0.5))
    return s, x.norm(dim=1) * s.untouched, {"mean": x.mean(), "t": s.clock.t.max(), "b": inputs.b.clone()}


def _step(scale: float = 2.0):
    return functools.partial(step, torch.tensor([scale, -1.0], dtype=torch.float64))  # constant: compiled in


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
    fn = _step()
    eager, state = State.initial(), State.initial()
    compiled = CompiledStep(fn, (state, *_inputs(0)), "toy")
    for seed in range(4):
        if seed == 2:  # state changed from outside between calls: in place, and replaced by a new tensor
            for s in (eager, state):
                s.x[0] = 10.0
                s.clock.t = torch.full((3,), 7.0, dtype=torch.float64)
        args = _inputs(seed)
        eager, norm, log = fn(eager, *args)
        state, norm_c, log_c = compiled(state, *args)
        assert torch.allclose(norm, norm_c) and log.keys() == log_c.keys()
        assert all(torch.allclose(log[k], log_c[k]) for k in log)
        assert torch.allclose(eager.x, state.x) and torch.equal(eager.count, state.count)
        assert torch.equal(eager.clock.t, state.clock.t) and isinstance(state.clock, Clock)
    assert float(state.clock.t[0]) == 8.0  # 7 + 0.5 + 0.5

    # a field the step passes through comes back as the argument itself (a caller's in-place write persists)
    untouched = state.untouched
    state, _, _ = compiled(state, *_inputs(5))
    assert state.untouched is untouched
    untouched[1] = 3.0
    before = state.x.clone()
    _, norm, _ = compiled(state, *_inputs(6))
    pair, u = _inputs(6)
    x = before * torch.tensor([2.0, -1.0]) + pair.a * u[:, None]
    assert torch.allclose(norm, x.norm(dim=1) * torch.tensor([1.0, 3.0, 1.0], dtype=torch.float64))

    # an input whose layout differs from the compiled one is refused, not read wrongly
    state.x = torch.zeros(2, 3, dtype=torch.float64).t()
    with pytest.raises(RuntimeError, match="stride"):
        compiled(state, *_inputs(0))


def test_compiled_library_is_cached_per_graph_and_constants(cache):
    first = CompiledStep(_step(), (State.initial(), *_inputs(0)), "toy")
    files = sorted(cache.iterdir())
    assert files == [first.package] and not [p for p in cache.iterdir() if p.name.startswith(".")]
    mtime = first.package.stat().st_mtime_ns
    again = CompiledStep(_step(), (State.initial(), *_inputs(1)), "toy")
    assert again.package == first.package and first.package.stat().st_mtime_ns == mtime  # loaded, not rebuilt
    other = CompiledStep(_step(scale=3.0), (State.initial(), *_inputs(0)), "toy")
    assert other.package != first.package  # another constant: another library
