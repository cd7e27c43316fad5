"""Tests of the gait-library schema, writer, reader and Bézier evaluation on a synthetic 2-domain library."""

from __future__ import annotations

import dataclasses
import os
import shutil

import h5py
import numpy as np
import pytest

from hybridopt import gaitlib
from hybridopt.bezier import bernstein_derivative_basis, bezier_derivative_eval, bezier_eval, bezier_fit
from hybridopt.gaitlib import (
    SCHEMA,
    SCHEMA_VERSION,
    GaitData,
    GaitLibrary,
    GaitLibraryError,
    LibraryHeader,
    write_library,
)

NQ, NV, NU, NC, N_OUT, DEGREE = 11, 10, 4, 2, 3, 5
NODES = (7, 5)  # nodes per domain; the last domain also gets a node at the very end of the step


def make_header() -> LibraryHeader:
    return LibraryHeader(
        robot="toy",
        robot_model_sha256="ab" * 32,
        hybridopt_version="0.1.0",
        created="2025-01-02T03:04:05+00:00",
        problem_yaml="robot: toy\nspeeds: [1.0, 1.5, 2.0]  # ünïcode\n",
        joint_names=["l_hip", "l_knee", "r_hip", "r_knee"],
        actuated_v_index=np.array([6, 7, 8, 9]),
        output_names=["com_x", "swing_z", "knee"],
        output_kinds=["com", "frame_position", "joint"],
    )


def make_gait(rng: np.random.Generator, speed: float) -> GaitData:
    """A consistent stance+flight gait: node times inside each domain, outputs = the Bézier of that domain."""
    durations = np.array([0.3 + 0.05 * speed, 0.1 + 0.02 * speed])
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    t, dom, s = [], [], []
    for d, (n, T0, T) in enumerate(zip(NODES, starts, durations, strict=True)):
        local = np.linspace(0.0, 1.0, n, endpoint=False)
        if d == len(NODES) - 1:
            local = np.append(local, 1.0)
        t.extend(T0 + T * local)
        dom.extend([d] * len(local))
        s.extend(local)
    t, dom, s = np.array(t), np.array(dom, dtype=np.int64), np.array(s)
    N = len(t)
    bez = rng.normal(size=(len(durations), N_OUT, DEGREE + 1))
    outputs = np.array([bezier_eval(bez[d], si)[0] for d, si in zip(dom, s, strict=True)])
    outputs_dot = np.array([bezier_derivative_eval(bez[d], si)[0] / durations[d] for d, si in zip(dom, s, strict=True)])
    return GaitData(
        speed=speed,
        step_length=speed * durations.sum(),
        step_duration=float(durations.sum()),
        domains=["left_stance", "flight"],
        domain_durations=durations,
        bezier=bez,
        converged=True,
        solver_status="Solve_Succeeded",
        iterations=int(rng.integers(5, 50)),
        solve_time_s=float(rng.uniform(0.1, 2.0)),
        objective=float(rng.uniform(1, 10)),
        max_constraint_violation=1e-9,
        t=t,
        domain_index=dom,
        q=rng.normal(size=(N, NQ)),
        v=rng.normal(size=(N, NV)),
        a=rng.normal(size=(N, NV)),
        tau=rng.normal(size=(N, NU)),
        contact_wrench=rng.normal(size=(N, NC, 6)),
        contact_point=rng.normal(size=(N, NC, 3)),
        contact_names=["left_sole", "right_sole"],
        contact_bodies=["left_ankle_roll_link", "right_ankle_roll_link"],
        outputs=outputs,
        outputs_dot=outputs_dot,
        extra={"impact_impulse": rng.normal(size=(NC, 6)), "tags": np.array(["a", "bé"])},
    )


@pytest.fixture
def library(tmp_path):
    """(path, header, gaits, standing) of a written 3-gait library; gaits inserted out of speed order."""
    rng = np.random.default_rng(0)
    gaits = {"run_b": make_gait(rng, 1.5), "run_c": make_gait(rng, 2.0), "run_a": make_gait(rng, 1.0)}
    standing = dataclasses.replace(make_gait(rng, 0.0), step_length=0.0, extra={})
    path = tmp_path / "toy.h5"
    header = make_header()
    write_library(path, header, gaits, standing)
    return path, header, gaits, standing


def assert_same(x, y, where: str) -> None:
    if isinstance(x, np.ndarray) and x.dtype.kind in "US":
        x = x.tolist()
    if isinstance(y, np.ndarray) and y.dtype.kind in "OUS":
        y = y.tolist()
    if isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray), where
        assert x.dtype == y.dtype and x.shape == y.shape, where
        assert np.array_equal(x, y), where
    else:
        assert type(x) is type(y) or isinstance(x, float | int), where
        assert x == y, where


def test_round_trip_preserves_every_array_and_attr(library):
    path, header, gaits, standing = library
    with GaitLibrary.open(path) as lib:
        for f in dataclasses.fields(LibraryHeader):
            assert_same(getattr(header, f.name), getattr(lib.header, f.name), f"header.{f.name}")
        for name, g in [*gaits.items(), ("standing", standing)]:
            got = lib.standing.data if name == "standing" else lib.gait(name).data
            for f in dataclasses.fields(GaitData):
                if f.name == "extra":
                    assert set(got.extra) == set(g.extra), name
                    for k in g.extra:
                        assert_same(g.extra[k], got.extra[k], f"{name}.extra.{k}")
                else:
                    assert_same(getattr(g, f.name), getattr(got, f.name), f"{name}.{f.name}")
    with h5py.File(path) as f:  # the schema's fixed root attrs, and strings stored as variable-length UTF-8
        assert f.attrs["schema"] == SCHEMA and f.attrs["schema_version"] == SCHEMA_VERSION
        assert h5py.check_string_dtype(f["joint_names"].dtype).encoding == "utf-8"
        assert h5py.check_string_dtype(f["joint_names"].dtype).length is None


def test_names_sorted_by_speed_and_standing(library, tmp_path):
    path, header, gaits, _ = library
    lib = GaitLibrary.open(path)
    assert lib.names == ["run_a", "run_b", "run_c"]
    np.testing.assert_array_equal(lib.speeds, [1.0, 1.5, 2.0])
    assert lib.standing is not None and lib.standing.speed == 0.0
    with pytest.raises(KeyError, match="run_x"):
        lib.gait("run_x")
    write_library(tmp_path / "no_stand.h5", header, gaits)
    assert GaitLibrary.open(tmp_path / "no_stand.h5").standing is None


def test_desired_at_node_times_matches_bezier_of_the_right_domain(library):
    path, _, gaits, _ = library
    lib = GaitLibrary.open(path)
    for name, g in gaits.items():
        gait = lib.gait(name)
        phase = g.t / g.step_duration
        np.testing.assert_array_equal(gait.domain_at(phase), g.domain_index)
        y, ydot = gait.desired(phase)
        np.testing.assert_allclose(y, g.outputs, atol=1e-12)
        np.testing.assert_allclose(ydot, g.outputs_dot, atol=1e-10)
        # independently: node 1 lies in domain 0, the last node is the end of domain 1 (s = 1)
        starts = np.concatenate([[0.0], np.cumsum(g.domain_durations)])
        s1 = (g.t[1] - starts[0]) / g.domain_durations[0]
        np.testing.assert_allclose(y[1], bezier_eval(g.bezier[0], s1)[0], atol=1e-12)
        np.testing.assert_allclose(y[-1], g.bezier[1, :, -1], atol=1e-12)


def test_phase_wrapping_and_boundaries(library):
    gait = GaitLibrary.open(library[0]).gait("run_b")
    boundary = gait.domain_durations[0] / gait.step_duration
    phases = [0.0, boundary - 1e-9, boundary, 0.999, 1.0]
    np.testing.assert_array_equal(gait.domain_at(phases), [0, 0, 1, 1, 1])
    y, ydot = gait.desired(np.array([0.25, 1.25, -0.75, 3.25]))
    for k in (1, 2, 3):
        np.testing.assert_allclose(y[k], y[0], atol=1e-12)
        np.testing.assert_allclose(ydot[k], ydot[0], atol=1e-9)
    y0, _ = gait.desired(0.0)
    y1, _ = gait.desired(1.0)
    np.testing.assert_allclose(y0[0], gait.bezier[0, :, 0], atol=1e-14)
    np.testing.assert_allclose(y1[0], gait.bezier[1, :, -1], atol=1e-14)


def test_ydot_is_the_time_derivative_of_y(library):
    gait = GaitLibrary.open(library[0]).gait("run_c")
    T = gait.step_duration
    b = gait.domain_durations[0] / T
    phase = np.concatenate([np.linspace(0.02, b - 0.02, 9), np.linspace(b + 0.02, 0.98, 9)])
    h = 1e-6  # seconds
    yp, _ = gait.desired(phase + h / T)
    ym, _ = gait.desired(phase - h / T)
    _, ydot = gait.desired(phase)
    fd = (yp - ym) / (2 * h)
    np.testing.assert_allclose(ydot, fd, rtol=1e-6, atol=1e-6)
    assert np.abs(ydot).max() > 1.0  # durations < 1 s make the time derivative larger than d/ds


def test_bezier_fit_recovers_exact_coefficients():
    rng = np.random.default_rng(1)
    coeffs = rng.normal(size=(N_OUT, DEGREE + 1))
    s = np.linspace(0, 1, 23)
    np.testing.assert_allclose(bezier_fit(s, bezier_eval(coeffs, s), DEGREE), coeffs, atol=1e-10)
    # a cubic in the monomial basis is reproduced exactly by a degree-5 fit, derivative included
    poly = np.polynomial.Polynomial([0.3, -1.0, 2.0, 0.7])
    c5 = bezier_fit(s, poly(s), 5)
    assert c5.shape == (1, 6)
    ss = rng.uniform(0, 1, 17)
    np.testing.assert_allclose(bezier_eval(c5, ss)[:, 0], poly(ss), atol=1e-10)
    np.testing.assert_allclose(bezier_derivative_eval(c5, ss)[:, 0], poly.deriv()(ss), atol=1e-9)
    with pytest.raises(ValueError, match="at least 6 samples"):
        bezier_fit(s[:4], poly(s[:4]), 5)


def test_bezier_end_points_and_per_sample_coefficients():
    c = np.array([[1.0, 4.0, -2.0, 3.0]])
    np.testing.assert_allclose(bezier_eval(c, [0.0, 1.0])[:, 0], [1.0, 3.0])
    np.testing.assert_allclose(bezier_derivative_eval(c, [0.0, 1.0])[:, 0], [3 * (4 - 1), 3 * (3 + 2)])
    stacked = np.stack([c, 2 * c])  # [len(s), n_out, M+1]: each sample its own curve
    np.testing.assert_allclose(bezier_eval(stacked, [0.0, 1.0])[:, 0], [1.0, 6.0])


def test_nearest(library):
    lib = GaitLibrary.open(library[0])
    assert [lib.nearest(v).name for v in (-1.0, 1.2, 1.3, 1.76, 9.0)] == [
        "run_a",
        "run_a",
        "run_b",
        "run_c",
        "run_c",
    ]


def test_interpolate(library):
    path, _, gaits, _ = library
    lib = GaitLibrary.open(path)
    a, b = gaits["run_a"], gaits["run_b"]
    mid = lib.interpolate(1.25)
    assert mid.interpolated and mid.speed == 1.25 and mid.q is None and mid.t is None
    np.testing.assert_allclose(mid.bezier, (a.bezier + b.bezier) / 2, atol=1e-14)
    np.testing.assert_allclose(mid.domain_durations, (a.domain_durations + b.domain_durations) / 2, atol=1e-14)
    assert mid.step_length == pytest.approx((a.step_length + b.step_length) / 2, abs=1e-14)
    assert mid.step_duration == pytest.approx(mid.domain_durations.sum(), abs=1e-14)
    y, _ = mid.desired([0.0])
    np.testing.assert_allclose(y[0], (a.bezier[0, :, 0] + b.bezier[0, :, 0]) / 2, atol=1e-14)
    quarter = lib.interpolate(1.875)  # between run_b and run_c, 3/4 of the way
    np.testing.assert_allclose(quarter.bezier, 0.25 * b.bezier + 0.75 * gaits["run_c"].bezier, atol=1e-14)
    np.testing.assert_allclose(lib.interpolate(2.0).bezier, gaits["run_c"].bezier, atol=1e-14)
    for bad in (0.5, 2.5):
        with pytest.raises(ValueError, match=r"\[1\.0, 2\.0\]"):
            lib.interpolate(bad)


def rewrite_attr(src, dst, key, value) -> None:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        f.attrs[key] = value


def test_wrong_schema_and_version_are_rejected(library, tmp_path):
    path = library[0]
    rewrite_attr(path, tmp_path / "v2.h5", "schema_version", 2)
    msg = r"schema_version 2 found.*supports only schema_version 1"
    with pytest.raises(GaitLibraryError, match=msg) as e:
        GaitLibrary.open(tmp_path / "v2.h5")
    assert "v2.h5" in str(e.value)
    rewrite_attr(path, tmp_path / "other.h5", "schema", "someone.else")
    with pytest.raises(GaitLibraryError, match=r"schema 'someone\.else', expected 'hybridopt\.gaitlib'"):
        GaitLibrary.open(tmp_path / "other.h5")
    assert issubclass(GaitLibraryError, ValueError)


def test_missing_not_hdf5_and_broken_files_are_rejected(library, tmp_path):
    with pytest.raises(GaitLibraryError, match=r"nope\.h5: no such"):
        GaitLibrary.open(tmp_path / "nope.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(GaitLibraryError, match=r"text\.h5: not an HDF5 file"):
        GaitLibrary.open(tmp_path / "text.h5")
    shutil.copy(library[0], tmp_path / "broken.h5")
    with h5py.File(tmp_path / "broken.h5", "r+") as f:
        del f["gaits/run_b/tau"]
    with pytest.raises(GaitLibraryError, match=r"broken\.h5: invalid gait library.*tau"):
        GaitLibrary.open(tmp_path / "broken.h5")


def test_nan_in_q_raises_and_leaves_no_file(tmp_path):
    rng = np.random.default_rng(2)
    g = make_gait(rng, 1.0)
    g.q[3, 4] = np.nan
    with pytest.raises(ValueError, match=r"gait 'run_x', array q: contains NaN"):
        write_library(tmp_path / "lib.h5", make_header(), {"run_x": g})
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    ("key", "bad"),
    [
        ("tau", np.zeros((3, NU))),
        ("contact_wrench", np.zeros((13, NC, 3))),
        ("bezier", np.zeros((2, N_OUT + 1, 4))),
        ("outputs_dot", None),
    ],
)
def test_shape_errors_name_gait_and_array(tmp_path, key, bad):
    g = dataclasses.replace(make_gait(np.random.default_rng(3), 1.0), **{key: bad})
    with pytest.raises(ValueError, match=f"gait 'run_y'.*{key}"):
        write_library(tmp_path / "lib.h5", make_header(), {"run_y": g})
    assert os.listdir(tmp_path) == []


def test_inconsistent_library_is_rejected(tmp_path):
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match="same speed"):
        write_library(tmp_path / "lib.h5", make_header(), {"a": make_gait(rng, 1.0), "b": make_gait(rng, 1.0)})
    g = make_gait(rng, 1.0)
    g.step_duration += 0.01
    with pytest.raises(ValueError, match="step_duration"):
        write_library(tmp_path / "lib.h5", make_header(), {"a": g})
    late = make_gait(rng, 1.0)
    late.t[-1] += 0.05  # a node after the end of the step
    with pytest.raises(ValueError, match="gait 'a', array t"):
        write_library(tmp_path / "lib.h5", make_header(), {"a": late})
    small = dataclasses.replace(make_gait(rng, 2.0), q=np.zeros((13, NQ - 1)))  # another robot's nq
    with pytest.raises(ValueError, match="gait 'b', array q"):
        write_library(tmp_path / "lib.h5", make_header(), {"a": make_gait(rng, 1.0), "b": small})
    assert os.listdir(tmp_path) == []


def test_failed_overwrite_keeps_the_old_file(library, tmp_path, monkeypatch):
    path, header, gaits, _ = library
    before = path.read_bytes()
    bad = dataclasses.replace(gaits["run_a"], v=gaits["run_a"].v.copy())
    bad.v[0, 0] = np.inf
    with pytest.raises(ValueError, match="array v"):
        write_library(path, header, {"run_a": bad})
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["toy.h5"]

    def boom(group, g):  # a failure half-way through writing, after the temporary file exists
        raise RuntimeError("disk full")

    monkeypatch.setattr(gaitlib, "_write_gait", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_library(path, header, gaits)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["toy.h5"]
    assert GaitLibrary.open(path).names == ["run_a", "run_b", "run_c"]


def test_derivative_basis_is_the_derivative_of_the_basis():
    """The optimizer imposes rates through the derivative basis: it must equal d/ds of the curve."""
    rng = np.random.default_rng(7)
    coeffs = rng.normal(size=(3, DEGREE + 1))
    s = np.linspace(0, 1, 11)
    assert np.allclose(coeffs @ bernstein_derivative_basis(s, DEGREE).T, bezier_derivative_eval(coeffs, s).T)
