"""The Blackboard agent: the shared table of the work's tasks (paper, "Blackboard service").

Role: holds the seven fields per task (IdWork, IdTask, Size, Complexity, T_est, T_real, Agent)
plus state, attempts and results, in SQLite (`magarro.agents.blackboard_store`), and answers:

- fipa-query, responder: `query-ref` with a `bb-query` -> `inform` `bb-rows` (one page that fits
  the ACL content limit; `next-offset` says where the next page starts);
- fipa-request, responder: `bb-create-work`, `bb-assign`, `bb-release` (from the Master only),
  `bb-write-estimate`, `bb-write-real` (the writer is the sender; T_real is the assignee's,
  written by the Master naming it, the journal of the tile it accepted, or by the assignee)
  -> `inform` `bb-rows`, or `failure` `bb-error` naming the reason;
- fipa-subscribe, responder: `bb-watch` -> agree, then `inform` `bb-progress` at once and after
  every write that changes the work's counts (so a client shows progress without polling);
  bounded per work and in all (`magarro.agents.blackboard_watches`); ended by cancel, by the
  subscriber's session (directed presence, as at the DF), or by its lease (`failure` `bb-error`
  `subscription-ended`).

Senders are compared by bare JID; both servers stamp them with the authenticated account
(magarro.platform.xmpp_server). With an `admission` check (the AMS), queries and writes from
agents that are not admitted are refused `unauthorised` (magarro.platform.admission).
State owned: the SQLite file; every SQLite call runs on the store's own thread.
"""

from __future__ import annotations

import asyncio
import time

from magarro.agents.blackboard_store import AsyncBlackboardStore, BlackboardError
from magarro.ontology.blackboard import (
    BLACKBOARD, ONTOLOGY_NAME, BbAddPass, BbAssign, BbCreateWork, BbError, BbErrorReason,
    BbQuery, BbRelease, BbRows, BbWatch, BbWriteEstimate, BbWriteReal,
)
from magarro.agents.blackboard_watches import TooMany, Watch, Watches
from magarro.platform.acl import MAX_CONTENT_BYTES
from magarro.platform.admission import AdmissionCheck, Everyone, not_admitted
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Reply, agree, failure, inform, refuse

# Room left in an ACL content for the envelope of a page of rows.
PAGE_BYTES = MAX_CONTENT_BYTES - 2048
_MASTER_ONLY = (BbCreateWork, BbAddPass, BbAssign, BbRelease)


def bare(jid: str) -> str:
    return jid.split("/", 1)[0]


def fit_page(page: BbRows, offset: int, budget: int = PAGE_BYTES) -> BbRows:
    """`page` cut down, from its end, until its encoding fits `budget` bytes."""
    rows = page.rows
    while rows and len(BLACKBOARD.encode(BbRows(rows=rows, total=page.total,
                                                next_offset=offset + len(rows)))) > budget:
        rows = rows[: len(rows) // 2]
    end = offset + len(rows)
    return BbRows(rows=rows, total=page.total, next_offset=end if end < page.total else None)


class BlackboardAgent(FipaAgent):
    """`BlackboardAgent(jid, password, db_path=..., masters={"master@host"})`; with no masters
    given, any agent may create, assign and release (a single trusted machine)."""

    def __init__(self, jid: str, password: str, *, db_path, masters=(),
                 admission: AdmissionCheck | None = None, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.admission: AdmissionCheck = admission or Everyone()
        self.db_path = db_path
        self.masters = frozenset(bare(m) for m in masters)
        self.store: AsyncBlackboardStore | None = None
        self.watches = Watches()
        self._notifying: dict[str, asyncio.Lock] = {}   # per work: informs go out in order

    async def setup(self) -> None:
        self.store = await AsyncBlackboardStore.open(self.db_path)
        self.serve_queries(ONTOLOGY_NAME, self._on_query)
        self.serve_requests(ONTOLOGY_NAME, self._on_request)
        self.serve_subscriptions(ONTOLOGY_NAME, self._on_watch, self._on_unwatch)
        if self.client is not None:
            self.client.add_event_handler("presence_unavailable", self._on_unavailable)

    async def stop(self) -> None:
        for watches in list(self.watches.by_work.values()):
            for watch in watches:
                self._forget(watch)
        await super().stop()
        if self.store is not None:
            await self.store.close()
            self.store = None

    def _refusal(self, incoming: Incoming, action: str) -> Reply | None:
        if self.admission.admitted(incoming.sender):
            return None
        return refuse(BbError(reason=BbErrorReason.UNAUTHORISED,
                              detail=not_admitted(incoming.sender, action)))

    async def _on_query(self, incoming: Incoming) -> Reply:
        if refusal := self._refusal(incoming, "read the Blackboard"):
            return refusal
        match incoming.content:
            case BbQuery() as query:
                return inform(fit_page(await self.store.query(query), query.offset))
            case other:
                return refuse(BbError(reason=BbErrorReason.BAD_VALUE,
                                      detail=f"{type(other).__name__} is not a bb-query"))

    async def _on_request(self, incoming: Incoming) -> Reply:
        if refusal := self._refusal(incoming, "write the Blackboard"):
            return refusal
        sender = bare(incoming.sender)
        match incoming.content:
            case BbCreateWork() | BbAddPass() | BbAssign() | BbRelease() as write:
                if self.masters and sender not in self.masters:
                    return refuse(BbError(reason=BbErrorReason.UNAUTHORISED,
                                          detail=f"only the Master may {type(write).__name__}"))
            case BbWriteReal(agent=str() as named) if bare(named) != sender and \
                    self.masters and sender not in self.masters:
                return refuse(BbError(reason=BbErrorReason.UNAUTHORISED,
                                      detail="only the Master may write T_real for another "
                                             "agent"))
            case BbWriteEstimate() | BbWriteReal():
                pass
            case other:
                return refuse(BbError(reason=BbErrorReason.BAD_VALUE,
                                      detail=f"{type(other).__name__} is not a blackboard write"))
        try:
            rows = await self.store.apply(incoming.content, sender)
        except BlackboardError as error:
            return failure(BbError(reason=error.reason, detail=error.detail))
        if self.watches.of(incoming.content.id_work):
            self.submit(self._notify(incoming.content.id_work))
        return inform(fit_page(rows, 0))

    # -- progress subscriptions --------------------------------------------------------------

    async def _on_watch(self, incoming: Incoming, subscription) -> Reply:
        if refusal := self._refusal(incoming, "watch the Blackboard"):
            return refusal
        if not isinstance(incoming.content, BbWatch):
            return refuse(BbError(reason=BbErrorReason.BAD_VALUE,
                                  detail=f"{type(incoming.content).__name__} is not a bb-watch"))
        watch = Watch(incoming.content.id_work, subscription,
                      time.monotonic() + incoming.content.lease)
        try:
            replaced = self.watches.add(watch)
        except TooMany as error:
            return refuse(BbError(reason=BbErrorReason.TOO_MANY, detail=str(error)))
        watch.timer = asyncio.get_running_loop().call_later(
            incoming.content.lease, lambda: self.submit(self._end(
                watch, f"the lease of {incoming.content.lease:g} s ran out")))
        for old in replaced:
            self.submit(self._end(old, f"replaced: more than {self.watches.per_work} "
                                       f"subscriptions to work {watch.work}", removed=True))

        async def first() -> None:  # the progress now, in order with later informs
            await self._notify(watch.work, only=watch)
        return agree(then=first)

    async def _on_unwatch(self, subscription) -> None:
        watch = self.watches.remove(subscription.key)
        if watch is not None:
            self._forget(watch)

    def _on_unavailable(self, presence) -> None:
        for watch in self.watches.of_subscriber(str(presence["from"])):
            self.log.info("presence unavailable: %s; its bb-watch of %s ends", watch.subscriber,
                          watch.work)
            self.watches.remove(watch.key)
            self._forget(watch)

    async def _notify(self, work: str, only: Watch | None = None) -> None:
        """The work's progress to each subscriber whose last inform said otherwise."""
        lock = self._notifying.setdefault(work, asyncio.Lock())
        async with lock:
            progress = await self.store.progress(work)
            for watch in [only] if only is not None else self.watches.of(work):
                if progress != watch.last and watch.subscription.active:
                    watch.last = progress
                    await watch.subscription.notify(progress)
        if not self.watches.of(work):
            self._notifying.pop(work, None)

    async def _end(self, watch: Watch, why: str, removed: bool = False) -> None:
        if not removed:
            self.watches.remove(watch.key)
        self._forget(watch)
        await watch.subscription.end(BbError(reason=BbErrorReason.SUBSCRIPTION_ENDED,
                                             detail=why))

    @staticmethod
    def _forget(watch: Watch) -> None:
        if watch.timer is not None:
            watch.timer.cancel()
            watch.timer = None
