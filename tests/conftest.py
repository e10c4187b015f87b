"""Shared fixtures: the default profile, the repository root and the shared test data folder."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TESTDATA = ROOT.parent / "shared" / "testdata" / "external"


def _group(item: pytest.Item) -> str | None:
    """The xdist group of a test that must not run beside its own kind.

    Browser tests (a demo and a chromium each) run one after another on one worker, the --help
    examples (three commands at a time, from one module fixture) on one worker: beside their
    own kind they would be four to six busy processes on two cores. Each has the other group or
    the rest of the suite beside it, which keeps the second core busy, as a lab machine's
    would be (the browser tests are meant to pass with both cores busy)."""
    if item.get_closest_marker("browser") is not None:
        return "browser"
    if item.path.name == "test_help_examples.py":
        return "help"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for it in items:
        group = _group(it)
        if group is not None:
            it.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def profile():
    from jerboa_lab.model.profile import load_profile

    return load_profile()


@pytest.fixture(scope="session")
def testdata() -> Path:
    if not TESTDATA.is_dir():
        pytest.skip(f"shared test data folder {TESTDATA} is absent")
    return TESTDATA
