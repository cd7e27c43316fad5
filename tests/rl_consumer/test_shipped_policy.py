"""The product's end: the shipped policy runs on the shipped library. A change to the library, the env or the
physics that breaks the policy fails here, in CI (which re-solves the library before the tests), instead of in a
user's evaluation."""

from __future__ import annotations

import pytest

from rl_consumer.play import play
from tests import ROOT

POLICY = ROOT / "policies" / "g1_run"
LIBRARY = ROOT / "library" / "g1_run.h5"
SPEEDS = [1.5, 2.0, 2.5]


@pytest.mark.skipif(not LIBRARY.is_file(), reason="library/g1_run.h5 not built")
def test_the_shipped_policy_runs_with_flight_at_the_commanded_speed():
    """Nominal physics, 6 s at each speed from the reference's states: no fall, the speed within 0.25 m/s of the
    command, both feet off the ground part of the time, and the CLF value near the reference's (a policy that
    survives by shuffling has a large V and no flight)."""
    report = play(POLICY, speeds=SPEEDS, duration_s=6.0, envs_per_speed=1)
    for result in report.results:
        assert result.survival == 1.0, result
        assert result.vx_error < 0.25, result
        assert result.flight_fraction > 0.15, result
        assert result.mean_V < 6.0, result
