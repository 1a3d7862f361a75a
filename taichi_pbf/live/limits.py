"""Fair sharing: what one client may cost the live server, so that no client stalls the others.

- per connection, a budget of messages and bytes a second (`Inbound`): beyond it messages are
  dropped, with one line a second to that client, and a client that goes on (more than
  FLOOD_DROPS dropped within FLOOD_WINDOW_S) is closed;
- per address (`Addresses`), a budget of new WebSockets, and none at all for FLOOD_PENALTY_S
  after one of its connections was closed for flooding;
- per address, a budget of HTTP requests of any kind (`Requests`: the page, its files, the
  Picture, WebSocket upgrades, refused ones too): beyond it 429 with Retry-After; the table of
  addresses holds at most MAX_ADDRESSES, the longest unseen forgotten first;
- record start/stop and reset at most once a second for all pages together (`Once`).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque

MESSAGES_PER_S, MESSAGE_BURST = 100.0, 200.0  # per connection
BYTES_PER_S, BYTES_BURST = 64e3, 256e3
FLOOD_DROPS = 400  # messages dropped within FLOOD_WINDOW_S: the connection is closed
FLOOD_WINDOW_S = 2.0
FLOOD_PENALTY_S = 5.0  # after closing a flooder, no new WebSocket from its address this long
CONNECTS_PER_S, CONNECT_BURST = 10.0, 30.0  # new WebSockets per address
TEXTS_QUEUED = 64  # notices and replies waiting for one page
MAX_CLIENTS = 100
ONCE_PER_S = 1.0  # record start/stop, reset
MAX_ADDRESSES = 1000  # addresses remembered; then forgotten all at once
# HTTP requests per address: a page load is about 6 (the page, its script and style, icons), a
# reload a second is 6 a second; the Picture is one a click. 429 beyond.
REQUESTS_PER_S, REQUEST_BURST = 50.0, 200.0


class Budget:
    """A token bucket: `rate` a second, at most `burst` saved up."""

    def __init__(self, rate: float, burst: float, clock=time.monotonic):
        self.rate, self.burst, self.clock = rate, burst, clock
        self.level, self.t = burst, clock()

    def take(self, amount: float = 1.0) -> bool:
        now = self.clock()
        self.level = min(self.burst, self.level + (now - self.t) * self.rate)
        self.t = now
        if self.level >= amount:
            self.level -= amount
            return True
        return False


class Inbound:
    """One connection's budget of messages and bytes."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.messages = Budget(MESSAGES_PER_S, MESSAGE_BURST, clock)
        self.bytes = Budget(BYTES_PER_S, BYTES_BURST, clock)
        self.drops: deque[float] = deque()  # times of dropped messages
        self._told = -1e9

    def admit(self, size: int) -> tuple[bool, str | None]:
        """(within the budget?, a line to tell the client, at most one a second)."""
        if self.messages.take() and self.bytes.take(size):
            return True, None
        now = self.clock()
        self.drops.append(now)
        while self.drops and now - self.drops[0] > FLOOD_WINDOW_S:
            self.drops.popleft()
        if now - self._told < 1.0:
            return False, None
        self._told = now
        return False, (f"too many messages: at most {MESSAGES_PER_S:g} a second and "
                       f"{BYTES_PER_S / 1e3:g} kB a second; dropping until the rate falls")

    @property
    def flooding(self) -> bool:
        return len(self.drops) > FLOOD_DROPS


class Addresses:
    """New WebSockets per remote address."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self._connects: dict[str, Budget] = {}
        self._penalty: dict[str, float] = {}  # address -> no WebSocket until then

    def refusal(self, remote: str) -> str | None:
        now = self.clock()
        if self._penalty.get(remote, 0.0) > now:
            return "this address flooded the server; try again in a few seconds"
        if len(self._connects) > MAX_ADDRESSES:
            self._connects.clear()
        budget = self._connects.setdefault(remote,
                                           Budget(CONNECTS_PER_S, CONNECT_BURST, self.clock))
        if not budget.take():
            return f"at most {CONNECTS_PER_S:g} new connections a second"
        return None

    def flooded(self, remote: str) -> None:
        if len(self._penalty) > MAX_ADDRESSES:
            self._penalty.clear()
        self._penalty[remote] = self.clock() + FLOOD_PENALTY_S


class Requests:
    """HTTP requests per remote address: a token bucket each, in a table of at most
    `max_addresses` (the address seen longest ago is forgotten first, so a sender cycling
    through addresses costs bounded memory and evicts only idle entries)."""

    def __init__(self, rate: float = REQUESTS_PER_S, burst: float = REQUEST_BURST,
                 max_addresses: int = MAX_ADDRESSES, clock=time.monotonic):
        self.rate, self.burst, self.max_addresses, self.clock = rate, burst, max_addresses, clock
        self._budgets: OrderedDict[str, Budget] = OrderedDict()
        self.refused = 0

    def __len__(self) -> int:
        return len(self._budgets)

    def admit(self, remote: str) -> float | None:
        """None when `remote` may make this request; else the seconds until it may again."""
        budget = self._budgets.get(remote)
        if budget is None:
            budget = self._budgets[remote] = Budget(self.rate, self.burst, self.clock)
            while len(self._budgets) > self.max_addresses:
                self._budgets.popitem(last=False)
        else:
            self._budgets.move_to_end(remote)
        if budget.take():
            return None
        self.refused += 1
        return (1.0 - budget.level) / self.rate

    @staticmethod
    def retry_after(wait: float) -> str:
        """The Retry-After header for a wait (whole seconds, at least 1)."""
        return str(max(1, math.ceil(wait)))


class Once:
    """Named actions at most once per ONCE_PER_S."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.last: dict[str, float] = {}

    def wait(self, what: str) -> float:
        """0 (and the action counts as done now), or the seconds left before it may be."""
        now = self.clock()
        left = self.last.get(what, -1e9) + ONCE_PER_S - now
        if left > 0:
            return left
        self.last[what] = now
        return 0.0


__all__ = ["Addresses", "Budget", "Inbound", "Once", "Requests"]
