"""One termination condition, taken by every long-running call.

Modelled on OMPL's ``PlannerTerminationCondition``: planning, checking,
replaying and simulating all take a :class:`Termination` and poll it
between steps; whoever started the work (the CLI on Ctrl-C, the service on a
cancelled RPC or a passed deadline, a test) stops it through the same object.
The work then ends with its own honest outcome — a planner reports
ABORTED or TIMEOUT, the checker leaves the undecided obligations UNKNOWN —
never with a guess.

Example
-------
>>> t = Termination.after(60.0)
>>> t.should_stop(), t.reason()
(False, '')
>>> t.cancel()
>>> t.should_stop(), t.reason()
(True, 'cancelled')
>>> Termination.after(0.0).reason()
'time limit of 0 s reached'
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import Callable, Iterator, Optional

__all__ = ["Termination", "Stopped"]

#: How often a watcher thread looks at the clock while waiting on the event (seconds).
POLL_SECONDS = 0.05

#: How far past its deadline a step that cannot be interrupted may be let run
#: (:meth:`Termination.check` with ``block``): half the second a limit is kept within.
OVERRUN_SECONDS = 0.5


class Stopped(Exception):
    """Raised by :meth:`Termination.check` once the condition holds.

    ``cancelled`` tells a cancellation (ABORTED) from a passed deadline (TIMEOUT).
    """

    def __init__(self, reason: str, cancelled: bool):
        super().__init__(reason)
        self.reason = reason
        self.cancelled = cancelled


class Termination:
    """Stop when cancelled or when a deadline passes, whichever comes first.

    Parameters
    ----------
    deadline : float, optional
        A ``time.monotonic()`` value; None for no deadline.
    event : threading.Event, optional
        Setting it cancels; one is created when none is given.
    limit : float, optional
        The time limit the deadline came from, for messages only.
    """

    def __init__(
        self, deadline: Optional[float] = None, event: Optional[threading.Event] = None, limit: Optional[float] = None
    ):
        if deadline is not None and math.isnan(deadline):
            raise ValueError("deadline must be a number, not NaN")
        self.deadline = None if deadline is None or deadline == math.inf else float(deadline)
        self.event = event if event is not None else threading.Event()
        self.limit = limit

    @classmethod
    def after(cls, seconds: Optional[float], event: Optional[threading.Event] = None) -> "Termination":
        """A condition that holds ``seconds`` from now (never for None or infinity), or when ``event`` is set."""
        if seconds is None or seconds == math.inf:
            return cls(None, event)
        if not seconds >= 0:
            raise ValueError(f"a time limit must be a number of seconds, not negative, got {seconds!r}")
        return cls(time.monotonic() + seconds, event, limit=seconds)

    @classmethod
    def never(cls) -> "Termination":
        """A condition that holds only once cancelled."""
        return cls()

    def within(self, seconds: Optional[float]) -> "Termination":
        """This condition, or ``seconds`` from now if that is sooner; cancelling either cancels both."""
        if seconds is None or seconds == math.inf:
            return self
        sub = Termination.after(seconds, self.event)
        if self.deadline is not None and self.deadline <= (sub.deadline or math.inf):
            return self
        return sub

    # -- the condition ---------------------------------------------------------

    def cancel(self) -> None:
        """Make the condition hold now (thread-safe)."""
        self.event.set()

    def cancelled(self) -> bool:
        return self.event.is_set()

    def expired(self) -> bool:
        return self.deadline is not None and time.monotonic() >= self.deadline

    def should_stop(self) -> bool:
        return self.cancelled() or self.expired()

    def time_left(self) -> float:
        """Seconds until the deadline (infinity without one, 0 once stopped)."""
        if self.cancelled():
            return 0.0
        if self.deadline is None:
            return math.inf
        return max(0.0, self.deadline - time.monotonic())

    def reason(self) -> str:
        """Why the condition holds ("cancelled", "time limit of … s reached"), or "" while it does not."""
        if self.cancelled():
            return "cancelled"
        if self.expired():
            return self._limit_text()
        return ""

    def check(self, block: float = 0.0) -> None:
        """Raise :class:`Stopped` if the condition holds.

        With ``block``, the estimated seconds of a step about to run that
        cannot be interrupted (a native call that holds the interpreter),
        also raise when that step would end more than :data:`OVERRUN_SECONDS`
        past the deadline: a request is kept within a second of its limit
        even where nothing can be polled.
        """
        if self.should_stop():
            raise Stopped(self.reason(), self.cancelled())
        left = self.time_left()
        if block > 0.0 and self.deadline is not None and left + OVERRUN_SECONDS < block:
            raise Stopped(
                f"{self._limit_text()}: stopped {left:.1f} s early, before a step of about {block:.1f} s "
                "that cannot be interrupted",
                False,
            )

    def _limit_text(self) -> str:
        return f"time limit of {self.limit:g} s reached" if self.limit is not None else "time limit reached"

    # -- for code that blocks ----------------------------------------------------

    @contextlib.contextmanager
    def watch(self, on_stop: Callable[[], None]) -> Iterator[None]:
        """Call ``on_stop`` once (from another thread) if the condition comes to hold during the block.

        For calls that block inside native code, e.g. ``watch(z3_context.interrupt)``.
        """
        done = threading.Event()

        def run():
            while not done.is_set():
                wait = POLL_SECONDS if self.deadline is None else min(POLL_SECONDS, max(0.0, self.time_left()))
                if self.event.wait(wait) or self.expired():
                    if not done.is_set():
                        on_stop()
                    return

        watcher = threading.Thread(target=run, name="termination-watch", daemon=True)
        watcher.start()
        try:
            yield
        finally:
            done.set()

    def __repr__(self) -> str:
        left = self.time_left()
        return f"Termination(time_left={left:.3g}, cancelled={self.cancelled()})"
