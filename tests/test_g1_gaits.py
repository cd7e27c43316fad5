"""G1: the standing pose solved from scratch and verified by engines that did not produce it."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from hybridopt.gaitlib import write_library
from hybridopt.solve.continuation import solve_library
from hybridopt.solve.library import build, library_header
from hybridopt.verify import check_gait

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_g1_standing_pose_solves_and_verifies_with_mujoco(tmp_path: Path):
    import mujoco

    from hybridopt.gaitlib import GaitLibrary
    from hybridopt.model.mujoco_model import build_mujoco_model

    robot, config, tr = build(ROOT / "robots" / "g1" / "stand.yaml")
    report = solve_library(tr, [0.0], config.ipopt, log=io.StringIO())
    path = tmp_path / "stand.h5"
    write_library(path, library_header(robot, config), report.gaits)
    gait = GaitLibrary.open(path).gait("v0_000")
    mj = build_mujoco_model(robot)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    check = check_gait(robot, config, gait, mujoco_model=mj)
    assert check.ok, check.failures
    assert check.metrics["mujoco_residual"] < 1e-6  # MuJoCo's inverse dynamics agree with the stored torques
    assert np.abs(gait.v).max() < 1e-3  # standing still
    assert np.all(gait.contact_wrench[:, :, 2] > 0.2 * robot.mass * 9.81)  # both feet carry weight
    assert 0.6 < gait.q[0, 2] < 0.8  # pelvis height of a standing G1
