"""Ahead-of-time compiled env steps: a method of the env exported (torch.export, non-strict) and compiled by
AOTInductor into a shared library, cached on disk.

Why not torch.compile: its machinery around each call of the step's graph (guards on ~60 input tensors, a Python
wrapper that allocates ~70 buffers and ~70 views one call at a time, the replay of the attribute writes) cost
~0.3 ms per call warm and ~0.6 ms right after the physics step at 64 envs, as much as the graph's kernel.
AOTInductor's runner does all of it in C++: one call with a list of tensors, a list back (~0.3 ms in all after
the physics, measured beside torch.compile's graph of the same function).

The contract that buys this: the method's *state* (the attributes it reads that change between calls: episode
clocks, commands, the gait selection, randomized gains) is named, passed in as inputs and, where the method
assigns it, handed back and assigned again. Every other tensor the method reads is constant for the env's life and
compiled into the library; so is every Python value (the config). State the method updates in place is updated
in place by the library too. Inputs must keep the dtype, shape and strides they had when it was compiled (the
library checks each call: ``AOTI_RUNTIME_CHECK_INPUTS``, set here unless the user set it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import operator
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
from torch._inductor.runtime import cache_dir_utils

# the generated libraries check every input's dtype, sizes and strides against the compiled ones (a few ns each)
# when this is set: a tensor that changed layout raises instead of being read wrongly
os.environ.setdefault("AOTI_RUNTIME_CHECK_INPUTS", "1")


def cache_directory() -> Path:
    """Where compiled steps are kept: beside inductor's own cache (``TORCHINDUCTOR_CACHE_DIR`` or its default),
    so that one setting moves or clears both."""
    return Path(cache_dir_utils.cache_dir()) / "rl_consumer_aot"


def _attr_path(path: str) -> tuple[Callable[[Any], Any] | None, str]:
    """(getter of the object that holds attribute `path`, its last name): "commands.vy" -> (get commands, "vy")."""
    owner, _, name = path.rpartition(".")
    return (operator.attrgetter(owner) if owner else None), name


class Structure:
    """The nesting of tuples, lists, dicts (fixed keys) and dataclasses around the tensors of an example value,
    to flatten values of that shape into their tensors and build them back. Per step this is ~10x cheaper than
    torch's generic pytree (in Python; ~5 against ~60 µs for the step's results), which looks up each node's type
    in its registry on every call."""

    def __init__(self, example: Any) -> None:
        self.flatten: Callable[[Any], list[torch.Tensor]] = self._flattener(example)
        build = self._builder(example)
        self.unflatten: Callable[[Sequence[torch.Tensor]], Any] = lambda leaves: build(iter(leaves))

    @classmethod
    def _children(cls, value: Any) -> tuple[Callable[[Any], tuple], list[Any]] | None:
        """(getter of the children, the children) of a container, None for a tensor."""
        if isinstance(value, torch.Tensor):
            return None
        if isinstance(value, (tuple, list)):
            return tuple, list(value)
        if isinstance(value, dict):
            keys = list(value)
            return (lambda d: tuple(d[k] for k in keys)), list(value.values())
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            names = [f.name for f in dataclasses.fields(value)]
            return (lambda o: tuple(getattr(o, n) for n in names)), [getattr(value, n) for n in names]
        raise TypeError(f"compiled steps take and return tensors in tuples, dicts or dataclasses, not {type(value)}")

    @classmethod
    def _flattener(cls, example: Any) -> Callable[[Any], list[torch.Tensor]]:
        node = cls._children(example)
        if node is None:
            return lambda t: [t]
        get, children = node
        parts = [cls._flattener(c) for c in children]
        return lambda v: [leaf for part, child in zip(parts, get(v), strict=True) for leaf in part(child)]

    @classmethod
    def _builder(cls, example: Any) -> Callable[[Iterator[torch.Tensor]], Any]:
        node = cls._children(example)
        if node is None:
            return next
        parts = [cls._builder(c) for c in node[1]]
        if isinstance(example, dict):
            keys = list(example)
            return lambda it: {k: part(it) for k, part in zip(keys, parts, strict=True)}
        kind = list if isinstance(example, list) else tuple if isinstance(example, tuple) else type(example)
        if kind in (list, tuple):
            return lambda it: kind(part(it) for part in parts)
        return lambda it: kind(*[part(it) for part in parts])


class CompiledStep:
    """A method of `owner` compiled ahead of time; called like the method, with the same side effects on the
    owner's state attributes."""

    def __init__(self, owner: Any, method: Callable, state: Sequence[str], args: tuple, name: str) -> None:
        self.owner, self.state = owner, tuple(state)
        self._read_state = operator.attrgetter(*self.state)
        self.written: tuple[str, ...] = ()
        self._inputs = Structure(args)
        self._outputs: Structure | None = None  # of (result, written), known once traced
        program = self._export(method, args)
        self.package = _compile(program, name)
        loader = torch._inductor.aoti_load_package(str(self.package), run_single_threaded=True).loader
        self._run = loader.boxed_run
        self._setters = [_attr_path(p) for p in self.written]

    def __call__(self, *args: Any) -> Any:
        outputs = self._run([*self._read_state(self.owner), *self._inputs.flatten(args)])
        result, written = self._outputs.unflatten(outputs)
        owner = self.owner
        for (holder, name), value in zip(self._setters, written, strict=True):
            setattr(holder(owner) if holder else owner, name, value)
        return result

    def _export(self, method: Callable, args: tuple) -> torch.export.ExportedProgram:
        """Trace `method` with the state attributes replaced by the tracer's inputs; which of them the method
        assigns, and the structure of what it returns, are recorded for the calls. The owner is restored after."""
        owner, state = self.owner, self.state
        setters = [_attr_path(p) for p in state]
        holders = [(holder(owner) if holder else owner, name) for holder, name in setters]
        saved = [(obj, name, getattr(obj, name)) for obj, name in holders]
        saved_all = dict(vars(owner))
        n_state = len(state)

        def flat_step(*flat: torch.Tensor) -> tuple[torch.Tensor, ...]:
            for (holder, name), value in zip(setters, flat[:n_state], strict=True):
                setattr(holder(owner) if holder else owner, name, value)
            result = method(*self._inputs.unflatten(flat[n_state:]))
            now = operator.attrgetter(*state)(owner)
            changed = [p for p, before, after in zip(state, flat[:n_state], now, strict=True) if after is not before]
            # and results the method keeps on the owner without reading them (the env's latest tracking)
            kept = [k for k, v in vars(owner).items() if k not in state and v is not saved_all.get(k)]
            self.written = (*changed, *kept)
            written = [operator.attrgetter(p)(owner) for p in self.written]
            self._outputs = Structure((result, written))
            return tuple(self._outputs.flatten((result, written)))

        class Flat(torch.nn.Module):
            def forward(self, *flat: torch.Tensor) -> tuple[torch.Tensor, ...]:
                return flat_step(*flat)

        example = (*self._read_state(owner), *self._inputs.flatten(args))  # traced as fakes: their layouts
        try:
            with warnings.catch_warnings():  # torch's own deprecation notices while tracing
                warnings.simplefilter("ignore", FutureWarning)
                program = torch.export.export(Flat(), example, strict=False)
        finally:
            for obj, name, value in saved:
                setattr(obj, name, value)
            vars(owner).clear()
            vars(owner).update(saved_all)
        return program


def _compile(program: torch.export.ExportedProgram, name: str) -> Path:
    """The AOTInductor package of `program`, compiled once per graph, constants and torch build (a cache hit
    after that); written to a temporary name and renamed, so a failed compile leaves nothing behind."""
    key = hashlib.sha256()
    key.update(f"{torch.__version__} {torch._C._get_cpu_capability()}\n{program}".encode())
    for node in program.graph.nodes:
        if node.op == "placeholder" and isinstance(node.meta.get("val"), torch.Tensor):
            key.update(str(node.meta["val"].stride()).encode())
    for const_name, value in sorted(program.constants.items()):
        if isinstance(value, torch.Tensor):
            key.update(f"{const_name} {value.dtype} {tuple(value.shape)}".encode())
            key.update(value.detach().contiguous().cpu().numpy().tobytes())
    directory = cache_directory()
    path = directory / f"{name}-{key.hexdigest()[:24]}.pt2"
    if not path.is_file():
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".pt2", dir=directory)
        os.close(fd)
        print(f"compiling {name} ahead of time (about a minute; kept in {directory})", flush=True)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():  # torch's own deprecation notices while packaging
                warnings.simplefilter("ignore", FutureWarning)
                torch._inductor.aoti_compile_and_package(program, package_path=tmp)
            os.replace(tmp, path)
            print(f"compiled {name} in {time.perf_counter() - start:.0f} s", flush=True)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return path
