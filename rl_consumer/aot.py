"""Ahead-of-time compiled env steps: a pure function of tensors exported (torch.export, non-strict) and compiled
by AOTInductor into a shared library, cached on disk.

Why not torch.compile: its machinery around each call of the step's graph (guards on ~60 input tensors, a Python
wrapper that allocates ~70 buffers and ~70 views one call at a time, the replay of the attribute writes) cost
~0.3 ms per call warm and ~0.6 ms right after the physics step at 64 envs, as much as the graph's kernel.
AOTInductor's runner does all of it in C++: one call with a list of tensors, a list back (~0.3 ms in all after
the physics, measured beside torch.compile's graph of the same function).

The contract that buys this: the function is pure. What changes between calls (the env's
:class:`~rl_consumer.step.StepState`, the physics' read-out, the action) comes in as its arguments, and everything
it changes goes out in its result; whatever else it reads (the step's context, the config) is constant for the
env's life and compiled into the library. A result that is one of the arguments unchanged (a state field the step
does not touch) is handed back as that argument, not copied through the library. Inputs must keep the dtype,
shape and strides they had when it was compiled (the library checks each call: ``AOTI_RUNTIME_CHECK_INPUTS``, set
here unless the user set it).
"""

from __future__ import annotations

import dataclasses
import hashlib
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
    """A pure function of tensors (in tuples, dicts and dataclasses) compiled ahead of time; called like it."""

    def __init__(self, fn: Callable, args: tuple, name: str) -> None:
        self._inputs = Structure(args)
        self._outputs: Structure | None = None  # of the result, known once traced
        self._passed: list[int | None] = []  # per result leaf: the argument leaf it is, None if computed
        program = self._export(fn, args)
        self.package = _compile(program, name)
        loader = torch._inductor.aoti_load_package(str(self.package), run_single_threaded=True).loader
        self._run = loader.boxed_run

    def __call__(self, *args: Any) -> Any:
        leaves = self._inputs.flatten(args)
        computed = iter(self._run(list(leaves)))
        result = [next(computed) if j is None else leaves[j] for j in self._passed]
        return self._outputs.unflatten(result)

    def _export(self, fn: Callable, args: tuple) -> torch.export.ExportedProgram:
        """Trace `fn`; the structure of its result, and which of its leaves are arguments passed through, are
        recorded for the calls."""

        def flat_fn(*flat: torch.Tensor) -> tuple[torch.Tensor, ...]:
            result = fn(*self._inputs.unflatten(flat))
            self._outputs = Structure(result)
            leaves = self._outputs.flatten(result)
            position = {id(t): j for j, t in enumerate(flat)}
            self._passed = [position.get(id(t)) for t in leaves]
            return tuple(t for t, j in zip(leaves, self._passed, strict=True) if j is None)

        class Flat(torch.nn.Module):
            def forward(self, *flat: torch.Tensor) -> tuple[torch.Tensor, ...]:
                return flat_fn(*flat)

        example = tuple(self._inputs.flatten(args))  # traced as fakes: their layouts
        with warnings.catch_warnings():  # torch's own deprecation notices while tracing
            warnings.simplefilter("ignore", FutureWarning)
            return torch.export.export(Flat(), example, strict=False)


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
