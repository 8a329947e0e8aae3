"""How long a transfer waits and how often it asks again: the one retry and deadline policy of both backends.

The numbers are QGC's PlanManager's (MAVLINK.md: 1500 ms ack timeout, 5 retries); what this module adds is
the promise they make, the same for :mod:`.pymavlink_backend` and :mod:`.mavsdk_backend`:

* every request is sent at most ``retries + 1`` times, ``ack_timeout_s`` apart, so a vehicle that answers
  nothing ends the exchange after :attr:`RetryPolicy.silence_s` (9 s by default);
* during an upload the vehicle asks and we answer: an item asked for more than ``retries + 1`` times in one
  attempt, or no new item asked for within :attr:`RetryPolicy.silence_s`, ends it (a vehicle that keeps
  asking for item 0 is not taking it: answering it for ever is a hang);
* a transfer is started over (from MISSION_COUNT or MISSION_REQUEST_LIST) at most ``restarts`` times, and
  only after an attempt that got at least one item through (a lossy link makes progress before the vehicle
  gives up its side; a vehicle that answers nothing does not), so a silent vehicle fails after one
  :attr:`RetryPolicy.silence_s`;
* so one transfer of ``n`` items ends within :meth:`RetryPolicy.transfer_bound_s`, whatever the vehicle does;
  the mavsdk backend uses that bound as its guard around MAVSDK's own transfer.

Every failure says what was tried (:meth:`RetryPolicy.tried`, :meth:`RetryPolicy.restarted`).
"""

from __future__ import annotations

from dataclasses import dataclass

#: MAVSDK's MavlinkMissionTransferClient retries every request 5 times (fixed inside MAVSDK)
MAVSDK_RETRIES = 5


@dataclass(frozen=True)
class RetryPolicy:
    """Retries, restarts and the deadlines they imply. Times in seconds."""

    ack_timeout_s: float
    retries: int
    restarts: int

    @classmethod
    def of(cls, options, *, retries: int | None = None) -> "RetryPolicy":
        """The policy of :class:`~nica_mission.link.types.LinkOptions` (``retries`` overrides its count, for
        a backend whose count is fixed elsewhere)."""
        return cls(options.ack_timeout_s, options.retries if retries is None else retries, options.restarts)

    @property
    def tries(self) -> int:
        """How many times one request is sent at most (and one upload item answered)."""
        return self.retries + 1

    @property
    def silence_s(self) -> float:
        """The longest an exchange waits without progress: ``tries`` requests ``ack_timeout_s`` apart."""
        return self.tries * self.ack_timeout_s

    def attempt_bound_s(self, n_items: int) -> float:
        """An upper bound of one attempt: progress (the count, then each item) at least every :attr:`silence_s`."""
        return (max(n_items, 0) + 1) * self.silence_s

    def transfer_bound_s(self, n_items: int) -> float:
        """An upper bound of one whole transfer of ``n_items``: each attempt makes progress at least every
        :attr:`silence_s` (the count, then each item) or ends, and there are at most ``restarts + 1`` attempts
        (one when there are no items: a restart needs an item through)."""
        return ((self.restarts if n_items > 0 else 0) + 1) * self.attempt_bound_s(n_items)

    def may_restart(self, restarts_done: int, reached: int) -> bool:
        """Start the transfer over? Only within ``restarts``, and only after an attempt that ``reached`` item 0
        or further (-1: it got no item through)."""
        return restarts_done < self.restarts and reached >= 0

    def tried(self) -> str:
        """What one exchange tried, for messages: ``6 tries 1.5 s apart (9 s)``."""
        return f"{self.tries} tries {self.ack_timeout_s:g} s apart ({self.silence_s:g} s)"

    def restarted(self, restarts_done: int, what: str) -> str:
        """The end of a failure message: how often the transfer was started over, and why not again."""
        if restarts_done >= self.restarts:
            return f"; started the {what} over {restarts_done} times (the limit)"
        tail = "the last attempt got no item through, so it was not started over again"
        return f"; started the {what} over {restarts_done} times, {tail}" if restarts_done else \
            f"; no item got through, so the {what} was not started over"
