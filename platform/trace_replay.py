"""What the checker needs of a protocol table to replay a recorded dialogue, and the lookup.

The rules themselves live in `magarro.platform.protocols` (one `ProtocolTable` per protocol);
this module only adapts them to replay: a dialogue between a conversation's initiator and one
party, fed one performative at a time with the side that sent it. This is the platform's one
replay engine (`trace_check` on top): a live `Session` refuses a late or mislinked reply, while
a replay records it as a violation and goes on, so the checker classifies links and deadlines
itself and takes only the transitions from the tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Hashable, Protocol

from magarro.platform.protocols import PROTOCOLS
from magarro.platform.protocols.table import TIMEOUT, ProtocolTable, Side


class DialogueTable(Protocol):
    """A protocol's table as the checker replays it (one dialogue: initiator and one party)."""

    name: str

    @property
    def initial(self) -> Hashable: ...

    def step(self, state: Hashable, performative: str, by_initiator: bool) -> Hashable | None:
        """The next state, or None when this move is out of sequence in `state`."""

    def expected(self, state: Hashable, by_initiator: bool) -> tuple[str, ...]:
        """The performatives this side may send in `state`."""

    def is_final(self, state: Hashable) -> bool: ...

    def state_name(self, state: Hashable) -> str: ...


def lookup_table(protocol: str) -> DialogueTable | None:
    """The table for a protocol name, or None when the platform knows no such protocol."""
    table = PROTOCOLS.get(protocol)
    return None if table is None else TableReplay(table)


@dataclass(frozen=True, slots=True)
class TableReplay:
    """A `ProtocolTable` of `magarro.platform.protocols` seen as a `DialogueTable`."""

    table: ProtocolTable

    @property
    def name(self) -> str:
        return self.table.name

    @property
    def initial(self) -> str:
        return self.table.initial

    @staticmethod
    def _side(by_initiator: bool) -> Side:
        return Side.INITIATOR if by_initiator else Side.RESPONDER

    def step(self, state: str, performative: str, by_initiator: bool) -> str | None:
        if performative == TIMEOUT or self.table.is_terminal(state):
            return None  # a message is never the timer event; a finished dialogue takes nothing
        return self.table.next_state(state, self._side(by_initiator), performative)

    def expected(self, state: str, by_initiator: bool) -> tuple[str, ...]:
        side = self._side(by_initiator)
        return tuple(p for s, p in self.table.expected(state) if s is side and p != TIMEOUT)

    def is_final(self, state: str) -> bool:
        return self.table.is_terminal(state)

    def state_name(self, state: str) -> str:
        return str(state)
