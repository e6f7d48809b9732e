"""The render agents at the DF, kept up to date by a fipa-subscribe instead of repeated searches.

    directory = RenderDirectory(agent, df)
    directory.start()
    agents = await directory.render_agents()      # name -> advertised Capabilities (or None)
    await directory.changed()                     # the next change (an agent came, left, or
                                                  # changed what it advertises)

Used by the Master (who may be offered tasks: no DF search per auction loop or per 2 s), by
the farm (are the agents it started ready?) and by the client (why a work waits).

How the view is kept: subscribe first, then search once (the base), then apply each
`df-notification` (registered, modified, deregistered: also lease expiry and presence). A
notification that arrives while the base search is under way may be older or newer than the
base, so the base is taken and the notifications of that window replayed on it: each one sets
one entry to a definite value, so the last one per agent wins whichever side of the search it
fell (the DF answers in the order it acts, one XMPP stream).

While no subscription is open (before the first agree, the DF refused or the subscription
ended), `render_agents()` searches the DF as before, and the subscription is tried again after
`RETRY_S` (a back-off after an error, not a poll: an open subscription sends nothing while
nothing changes).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from magarro.agents.eligibility import advertised
from magarro.ontology.agent_management import (
    ONTOLOGY_NAME as AGENT_MANAGEMENT, DfAgentDescription, DfNotification, NotificationEvent,
    Result, Search, ServiceDescription,
)
from magarro.ontology.rendering import Capabilities

if TYPE_CHECKING:
    from magarro.platform.agent import FipaAgent

log = logging.getLogger("magarro.directory")

RENDER_SERVICE = "render"
RETRY_S = 5.0             # after the DF refused or ended the subscription
REQUEST_TIMEOUT_S = 10.0


def apply_notification(entries: dict[str, DfAgentDescription],
                       note: DfNotification) -> dict[str, DfAgentDescription]:
    """The entries after one DF notification (a new dict; the input is not changed)."""
    out = dict(entries)
    name = note.description.name
    if not name:
        return out
    if note.event is NotificationEvent.DEREGISTERED:
        out.pop(name, None)
    else:
        out[name] = note.description
    return out


def rebase(base: tuple[DfAgentDescription, ...],
           window: list[DfNotification]) -> dict[str, DfAgentDescription]:
    """A search result with the notifications received while it was under way replayed on it."""
    entries = {e.name: e for e in base if e.name}
    for note in window:
        entries = apply_notification(entries, note)
    return entries


class RenderDirectory:
    """The `service` entries of one DF, as one agent sees them."""

    def __init__(self, agent: FipaAgent, df: str, *, service: str = RENDER_SERVICE,
                 on_change: Callable[[], None] | None = None) -> None:
        self.agent, self.df, self.service = agent, df, service
        self.on_change = on_change
        self.entries: dict[str, DfAgentDescription] = {}
        self.live = False          # subscribed, and the base search applied
        self.version = 0           # + 1 on every change of `entries` or of `live`
        self._window: list[DfNotification] | None = None   # notifications during the search
        self._change: asyncio.Future | None = None
        self._task: asyncio.Task | None = None
        self._handle = None

    @property
    def template(self) -> DfAgentDescription:
        return DfAgentDescription(services=(ServiceDescription(type=self.service),))

    # -- reading ---------------------------------------------------------------------------

    def capabilities(self) -> dict[str, Capabilities | None]:
        """The agents offering the service, by the view as it is (no message)."""
        return advertised(self.entries.values(), self.service)

    async def render_agents(self) -> dict[str, Capabilities | None]:
        """The agents offering the service now: from the subscription while one is open, else
        from a DF search ({} when the DF does not answer)."""
        if self.live:
            return self.capabilities()
        found = await self._search()
        return {} if found is None else advertised(found, self.service)

    def changed(self) -> asyncio.Future:
        """A future that completes at the next change (share it; do not cancel it)."""
        if self._change is None or self._change.done():
            self._change = asyncio.get_running_loop().create_future()
        return self._change

    # -- following -------------------------------------------------------------------------

    def start(self) -> None:
        if self._task is None:
            self._task = asyncio.ensure_future(self._follow())

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        handle, self._handle = self._handle, None
        connected = self.agent.client is not None and self.agent.client.is_connected()
        if handle is not None and handle.active and connected:  # bounded: the DF may be gone
            with contextlib.suppress(Exception):
                await asyncio.wait_for(handle.cancel(timeout=1.0), 2.0)
        self.live = False

    async def _follow(self) -> None:
        while True:
            try:
                await self._subscribed_once()
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 (the view must outlive one broken subscription)
                log.exception("%s: DF subscription failed", self.agent.address)
            self._window = None
            self.live = False
            self._changed()   # a view that is no longer followed: readers search meanwhile
            await asyncio.sleep(RETRY_S)

    async def _subscribed_once(self) -> None:
        self._window = []
        if self.agent.client is not None:  # the DF ends the subscription with our session
            self.agent.client.send_presence(pto=self.df)
        handle = await self.agent.subscribe(self.df, Search(description=self.template),
                                            ontology=AGENT_MANAGEMENT, timeout=REQUEST_TIMEOUT_S,
                                            on_inform=self._on_inform)
        self._handle = handle
        if not handle.active:
            why = handle.outcome.kind if handle.outcome is not None else "no answer"
            log.info("%s: the DF did not agree to a subscription (%s); searching instead",
                     self.agent.address, why)
            return
        base = await self._search()
        if base is None:
            await handle.cancel(timeout=2.0)
            return
        window, self._window = self._window or [], None
        self.entries = rebase(base, window)
        self.live = True
        self._changed()
        outcome = await asyncio.shield(handle.ended)
        log.info("%s: DF subscription ended (%s); subscribing again", self.agent.address,
                 getattr(outcome, "kind", outcome))

    def _on_inform(self, incoming) -> None:
        note = incoming.content
        if not isinstance(note, DfNotification):
            return
        if self._window is not None:   # the base search is under way: replayed on it
            self._window.append(note)
            return
        entries = apply_notification(self.entries, note)
        if entries != self.entries:
            self.entries = entries
            self._changed()

    async def _search(self) -> tuple[DfAgentDescription, ...] | None:
        outcome = await self.agent.request(self.df, Search(description=self.template),
                                           ontology=AGENT_MANAGEMENT, timeout=REQUEST_TIMEOUT_S)
        if not outcome.ok or not isinstance(outcome.content, Result):
            log.warning("DF search failed: %s %s", outcome.kind, outcome.reason)
            return None
        return outcome.content.items

    def _changed(self) -> None:
        self.version += 1
        if self._change is not None and not self._change.done():
            self._change.set_result(self.version)
        if self.on_change is not None:
            self.on_change()


__all__ = ["RenderDirectory", "apply_notification", "rebase"]
