"""The one termination condition (finemotion.core.termination)."""

from __future__ import annotations

import math
import threading
import time

import pytest

from finemotion.core.termination import Stopped, Termination


def test_no_deadline_holds_only_once_cancelled():
    t = Termination.never()
    assert not t.should_stop() and t.time_left() == math.inf and t.reason() == ""
    t.check()  # does not raise
    t.cancel()
    assert t.should_stop() and t.time_left() == 0.0
    with pytest.raises(Stopped) as err:
        t.check()
    assert err.value.cancelled and err.value.reason == "cancelled"


def test_a_passed_deadline_is_a_timeout_not_a_cancellation():
    t = Termination(time.monotonic() - 1.0, limit=2.5)
    assert t.expired() and not t.cancelled()
    with pytest.raises(Stopped) as err:
        t.check()
    assert not err.value.cancelled and err.value.reason == "time limit of 2.5 s reached"


def test_within_takes_the_sooner_deadline_and_shares_the_cancel():
    outer = Termination.after(1000.0)
    inner = outer.within(0.0)
    assert inner.expired() and not outer.expired()
    assert outer.within(5000.0) is outer and outer.within(None) is outer
    loose = Termination.never().within(1000.0)
    loose.cancel()
    assert loose.cancelled()
    inner2 = outer.within(500.0)
    outer.cancel()
    assert inner2.cancelled()


@pytest.mark.parametrize("bad", [-1.0, math.nan])
def test_bad_limits_are_refused(bad):
    with pytest.raises(ValueError):
        Termination.after(bad)


def test_watch_calls_back_once_when_cancelled_and_not_after_the_block():
    t = Termination.never()
    fired = threading.Event()
    calls = []

    def on_stop():
        calls.append(1)
        fired.set()

    with t.watch(on_stop):
        t.cancel()
        assert fired.wait(10.0)
    assert calls == [1]
    quiet = Termination.never()
    with quiet.watch(lambda: calls.append(2)):
        pass
    quiet.cancel()
    assert calls == [1]


def test_watch_calls_back_when_the_deadline_passes():
    fired = threading.Event()
    with Termination(time.monotonic() - 1.0).watch(fired.set):
        assert fired.wait(10.0)
