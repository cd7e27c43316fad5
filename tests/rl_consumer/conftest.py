"""Fixtures shared by the rl_consumer tests."""

from __future__ import annotations

import pytest

from rl_consumer.synthetic import cached_synthetic_library


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> str:
    """The synthetic G1 library's path, written once per session (a test module may override this fixture)."""
    return str(cached_synthetic_library(tmp_path_factory.getbasetemp()))
