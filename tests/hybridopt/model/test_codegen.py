"""Generated C evaluates exactly what the SX graph does, and a second compile of the same code is a cache hit."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridopt.model.codegen import cache_directory, compile_functions
from hybridopt.model.robot import Robot


def test_compiled_rnea_equals_sx(rabbit: Robot, tmp_path, monkeypatch):
    monkeypatch.setenv("HYBRIDOPT_CACHE", str(tmp_path))
    sym = rabbit.symbolic
    q, v, a = ca.SX.sym("q", rabbit.nq), ca.SX.sym("v", rabbit.nv), ca.SX.sym("a", rabbit.nv)
    tau = sym.rnea(q, v, a)
    fn = ca.Function("rnea_rabbit_test", [q, v, a], [tau, ca.jacobian(tau, q)])
    compiled = compile_functions([fn])["rnea_rabbit_test"]
    rng = np.random.default_rng(0)
    for _ in range(5):
        args = rabbit.random_configuration(rng), rng.normal(size=rabbit.nv), rng.normal(size=rabbit.nv)
        for ours, ref in zip(compiled(*args), fn(*args), strict=True):
            assert np.abs(np.array(ours) - np.array(ref)).max() < 1e-12
    objects = list(cache_directory().glob("*.so"))
    assert len(objects) == 1
    mtime = objects[0].stat().st_mtime_ns
    compile_functions([fn])
    assert objects[0].stat().st_mtime_ns == mtime
