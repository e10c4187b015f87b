"""The pacer (webui/pacing.py): which pages hold the next page update back, and for how long."""

from __future__ import annotations

import threading
import time

import pytest

from jerboa_lab.webui.pacing import PagePacer, parse_report


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def sent(pacer: PagePacer, first: int, last: int, clock: Clock, dt: float = 0.04) -> None:
    for n in range(first, last + 1):
        clock.t += dt
        pacer.sent(n)


def test_reports_parse_and_garbage_is_refused():
    assert parse_report("12") == (12, False)
    assert parse_report(" 12 hidden ") == (12, True)
    assert parse_report("12 #7") == (12, False)  # the page's serial number: each report a change
    assert parse_report("12 hidden #8") == (12, True)
    for bad in ("", "undefined", "12 shown", "-1", "1.5", "1 2 3", "nan", "#3", "12 #x"):
        assert parse_report(bad) is None
    pacer = PagePacer()
    assert not pacer.report(1, "undefined")  # the clock line before its first update
    assert pacer.pages() == {}


def test_a_page_behind_by_in_flight_holds_and_its_report_releases():
    clock = Clock()
    pacer = PagePacer(in_flight=3, clock=clock)
    sent(pacer, 1, 10, clock)
    assert pacer.holding() == []  # no page has reported: none is waited for
    pacer.report(7, "8")
    assert pacer.holding() == []  # 2 behind < 3
    sent(pacer, 11, 11, clock)
    assert pacer.holding() == [7]  # 3 behind: update 12 waits
    pacer.report(7, "9")
    assert pacer.holding() == []


def test_a_hidden_page_and_a_closed_page_hold_nothing():
    clock = Clock()
    pacer = PagePacer(in_flight=2, clock=clock)
    sent(pacer, 1, 5, clock)
    pacer.report(1, "1 hidden")
    pacer.report(2, "1")
    assert pacer.holding() == [2]
    pacer.forget(2)
    assert pacer.holding() == []


def test_a_silent_page_stops_holding_after_stall_s_and_holds_again_when_it_reports():
    clock = Clock()
    pacer = PagePacer(in_flight=2, stall_s=3.0, clock=clock)
    sent(pacer, 1, 4, clock)
    pacer.report(1, "2")
    assert pacer.holding() == [1]
    clock.t += 2.9
    assert pacer.holding() == [1]
    clock.t += 0.2  # 3.1 s without a word: a hung tab does not stop the others
    assert pacer.holding() == []
    sent(pacer, 5, 8, clock)
    pacer.report(1, "3")  # drawing again, however far behind
    assert pacer.holding() == [1]


def test_a_page_that_starts_far_behind_but_draws_is_waited_for():
    """A page loading on a starved machine starts with a backlog older than stall_s; while it
    reports progress it is waited for (the case the pacer exists for)."""
    clock = Clock()
    pacer = PagePacer(in_flight=3, stall_s=3.0, clock=clock)
    sent(pacer, 1, 300, clock)  # 12 s of updates before the page's first report
    pacer.report(1, "20")
    assert pacer.holding() == [1]
    clock.t += 2.0
    pacer.report(1, "150")
    clock.t += 2.0  # the first undrawn update is 9 s old, but the page spoke 2 s ago
    assert pacer.holding() == [1]


def test_a_page_idle_through_a_pause_is_not_stalled_when_updates_resume():
    clock = Clock()
    pacer = PagePacer(in_flight=2, stall_s=3.0, clock=clock)
    sent(pacer, 1, 5, clock)
    pacer.report(1, "5")
    clock.t += 60.0  # a paused timeline: nothing sent, nothing reported
    sent(pacer, 6, 7, clock)
    assert pacer.holding() == [1]  # the stall clock runs from update 6, not from the pause


def test_wait_returns_when_the_report_comes_and_times_out_without_it():
    pacer = PagePacer(in_flight=1, stall_s=30.0)
    pacer.sent(1)
    pacer.sent(2)
    pacer.report(1, "1")
    t0 = time.monotonic()
    assert not pacer.wait(0.2)
    assert time.monotonic() - t0 >= 0.2
    threading.Timer(0.1, pacer.report, args=(1, "2")).start()
    assert pacer.wait(5.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        PagePacer(in_flight=0)
    with pytest.raises(ValueError):
        PagePacer(stall_s=0.0)


def test_a_page_repeating_an_old_number_is_stalled_all_the_same():
    """Only progress counts: a page that keeps saying the same (or a lower) number, as a hung
    page or a hostile one could, stops holding after stall_s; drawing again, it holds again."""
    clock = Clock()
    pacer = PagePacer(in_flight=2, stall_s=3.0, clock=clock)
    sent(pacer, 1, 6, clock)
    pacer.report(1, "3 #1")
    for k in range(2, 15):  # 3.25 s of repeats every 250 ms
        clock.t += 0.25
        pacer.report(1, f"{3 if k % 2 else 2} #{k}")
    assert pacer.holding() == []
    assert pacer.pages()[1].drawn == 3  # never lowered
    pacer.report(1, "4 #15")
    assert pacer.holding() == [1]
