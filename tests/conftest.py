"""Shared fixtures: the default profile, the repository root and the shared test data folder."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TESTDATA = ROOT.parent / "shared" / "testdata" / "external"


@pytest.fixture(scope="session")
def profile():
    from jerboa_lab.model.profile import load_profile

    return load_profile()


@pytest.fixture(scope="session")
def testdata() -> Path:
    if not TESTDATA.is_dir():
        pytest.skip(f"shared test data folder {TESTDATA} is absent")
    return TESTDATA
