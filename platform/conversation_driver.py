"""The SPADE side of an initiated conversation: one behaviour that runs one conversation object.

The object (`magarro.platform.protocols.dialogue`, `...contract_net_initiator`) decides
everything; the behaviour only waits for the next message of its conversation-id (SPADE routes
by template) or for the object's `wake_at`, feeds it, sends what it says, and hands its events
to the caller's `on_event`, which may answer with more actions (contract net's decision). An
`interrupt` future (a subscription's cancel) wakes the wait at once: no polling.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from spade.behaviour import OneShotBehaviour

from magarro.platform import codec
from magarro.platform.protocols.conversation import Actions

if TYPE_CHECKING:
    from magarro.platform.agent import FipaAgent

__all__ = ["Conversation", "drive", "execute"]


class Conversation(OneShotBehaviour):
    """Drives one initiated conversation (one or several sessions) to its end."""

    def __init__(self, runner: Callable[[Conversation], Awaitable[Any]]) -> None:
        super().__init__()
        self._runner = runner
        self.result: asyncio.Future = asyncio.get_event_loop().create_future()

    async def run(self) -> None:
        try:
            value = await self._runner(self)
        except BaseException as error:  # noqa: BLE001 (handed to the awaiting caller)
            if not self.result.done():
                self.result.set_exception(error)
            if isinstance(error, asyncio.CancelledError):
                raise
            return
        if not self.result.done():
            self.result.set_result(value)

    async def next_envelope(self, deadline: float | None,
                            interrupt: asyncio.Future | None = None) -> codec.Envelope | None:
        """The next well-formed message of this conversation before `deadline` (monotonic;
        None: no deadline), or None when the deadline passed or `interrupt` completed."""
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            getter = asyncio.ensure_future(self.queue.get())
            waits = {getter} if interrupt is None else {getter, interrupt}
            done, _ = await asyncio.wait(waits, timeout=left,
                                         return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                return None
            try:
                return codec.from_spade(getter.result())
            except codec.CodecError:  # dispatch answered it already
                continue


async def execute(agent: FipaAgent, actions: Actions,
                  on_event: Callable[[Any], Any] | None = None) -> None:
    """Logs, sends, then hands each event to `on_event` (whose Actions are executed in turn)."""
    for ok, line in actions.log:
        (agent.log.info if ok else agent.log.warning)(line)
    for msg in actions.send:
        await agent.send_acl(msg)
    for event in actions.events:
        more = on_event(event) if on_event is not None else None
        if asyncio.iscoroutine(more):
            more = await more
        if isinstance(more, Actions):
            await execute(agent, more, on_event)


async def drive(agent: FipaAgent, behaviour: Conversation, conversation, first: Actions,
                on_event: Callable[[Any], Any] | None = None,
                interrupt: Callable[[], asyncio.Future | None] | None = None,
                on_interrupt: Callable[[Any], Actions] | None = None) -> Any:
    """Runs `conversation` from its first actions until it ends; returns its outcome."""
    await execute(agent, first, on_event)
    while conversation.outcome is None:
        wake = conversation.wake_at
        deadline = None if wake is None else time.monotonic() + (wake - time.time())
        pending = interrupt() if interrupt is not None else None
        envelope = await behaviour.next_envelope(deadline, pending)
        if envelope is not None:
            actions = conversation.on_message(envelope.acl, time.time(), envelope.msg_id)
        elif pending is not None and pending.done():
            actions = on_interrupt(pending.result())
        else:
            actions = conversation.on_timeout(max(time.time(), wake or 0.0))
        await execute(agent, actions, on_event)
    return conversation.outcome
