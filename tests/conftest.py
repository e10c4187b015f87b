"""Shared fixtures: the default profile, the repository root and the shared test data folder."""

from __future__ import annotations

from collections.abc import Iterator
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
    would be (the browser tests are meant to pass with both cores busy). The tests that drive
    the real-time demo and assert on its robot or on how its page keeps up (marker
    ``exclusive``) never run beside the --help examples, whose live demos would make it six or
    more."""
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
    # An ``exclusive`` test waits for the --help examples to end (tests/machine_lock.py); run
    # last in its group, it finds them long done and waits for nothing. Only the group's own
    # places are reordered: xdist hands a group out where its items stand in the list.
    places = [i for i, it in enumerate(items) if _group(it) == "browser"]
    ordered = sorted(
        (items[i] for i in places), key=lambda it: it.get_closest_marker("exclusive") is not None
    )
    for i, it in zip(places, ordered, strict=True):
        items[i] = it


@pytest.fixture(autouse=True)
def _exclusive_machine(request: pytest.FixtureRequest) -> Iterator[None]:
    if request.node.get_closest_marker("exclusive") is None:
        yield
        return
    from tests.machine_lock import machine_lock

    factory = request.getfixturevalue("tmp_path_factory")
    with machine_lock(factory, exclusive=True) as waited:
        if waited > 1.0:
            print(f"waited {waited:.0f} s for the --help examples to end")
        yield


@pytest.fixture(scope="session")
def profile():
    from jerboa_lab.model.profile import load_profile

    return load_profile()


@pytest.fixture(scope="session")
def testdata() -> Path:
    if not TESTDATA.is_dir():
        pytest.skip(f"shared test data folder {TESTDATA} is absent")
    return TESTDATA
