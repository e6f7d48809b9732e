"""Traces written by the platform's own recorder (magarro.platform.tracing), for the tests.

`TraceScript` sends messages on a simulated clock: each `send` writes the sender's `send` record
and one `recv` record per receiver, exactly as the agents' recorders do. `platform_run` is a
realistic run of the platform (AMS and DF registration, a DF search, a contract-net round with a
failure, a blackboard query); the violation traces each break one rule of it.
"""

from __future__ import annotations

import itertools
import json
from datetime import datetime, timezone
from pathlib import Path

from magarro.platform.acl import AclMessage, Performative
from magarro.platform.tracing import TraceRecorder

DOMAIN = "localhost"
T0 = 1_760_000_000.0
_IDS = itertools.count(1)  # shared, so that ids stay unique across scripts writing one file


def jid(name: str) -> str:
    return f"{name}@{DOMAIN}"


class TraceScript:
    """Writes a trace as if agents exchanged the messages given, on a simulated clock."""

    def __init__(self, path: Path, *, t0: float = T0, latency: float = 0.0015) -> None:
        self.path = Path(path)
        self.recorder = TraceRecorder(self.path)
        self.recorder.run("test-run", "magarro-test", t=t0)
        self.now = t0
        self.latency = latency
        self.sent: list[tuple[str, AclMessage]] = []

    def close(self) -> Path:
        self.recorder.close()
        return self.path

    def __enter__(self) -> TraceScript:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def wait(self, seconds: float) -> None:
        self.now += seconds

    def deadline(self, seconds: float) -> datetime:
        return datetime.fromtimestamp(self.now + seconds, timezone.utc)

    def new_id(self, prefix: str) -> str:
        return f"{prefix}-{next(_IDS)}"

    def send(self, performative: str, sender: str, receivers: list[str], *,
             record_send: bool = True, record_recv: bool = True, gap: float = 0.004,
             **fields) -> AclMessage:
        """Send one message: its records, and the clock moved on by `gap` seconds."""
        message = AclMessage(performative=Performative(performative), sender=jid(sender),
                             receivers=tuple(jid(r) for r in receivers), **fields)
        msg_id = self.new_id("m")
        if record_send:
            self.recorder.record("send", message.sender, message, msg_id, t=self.now)
        if record_recv:
            for i, receiver in enumerate(message.receivers):
                self.recorder.record("recv", receiver, message, msg_id,
                                     t=self.now + self.latency * (i + 1))
        self.sent.append((msg_id, message))
        self.now += gap
        return message

    def reply(self, to: AclMessage, performative: str, sender: str, **fields) -> AclMessage:
        """A reply from `sender`: same conversation and protocol, in-reply-to echoed."""
        fields.setdefault("in_reply_to", to.reply_with)
        fields.setdefault("protocol", to.protocol)
        fields.setdefault("conversation_id", to.conversation_id)
        fields.setdefault("ontology", to.ontology)
        return self.send(performative, sender, [to.sender.split("@")[0]], **fields)


def _content(**value) -> str:
    return json.dumps(value, separators=(",", ":"))


def request(script: TraceScript, initiator: str, participant: str, action: dict, *,
            answer: str = "inform", agree: bool = True, ontology: str = "fipa-agent-management",
            result: dict | None = None) -> str:
    """One fipa-request conversation; returns its conversation-id."""
    conv = script.new_id(f"req-{initiator}")
    ask = script.send("request", initiator, [participant], protocol="fipa-request",
                      conversation_id=conv, reply_with=script.new_id("rw"),
                      reply_by=script.deadline(5.0), ontology=ontology,
                      content=_content(**action))
    script.wait(0.002)
    if agree:
        script.reply(ask, "agree", participant, content=_content(**action))
        script.wait(0.003)
    script.reply(ask, answer, participant, content=_content(**(result or {"done": action})))
    return conv


def contract_net_round(script: TraceScript, *, task: str, bidders: list[str], winner: str,
                       refuser: str | None = None, fails: bool = False) -> str:
    """Master's CFP for a task to every bidder; proposals, one refusal, award, result."""
    conv = script.new_id("cnet")
    cfp = script.send("cfp", "master", bidders, protocol="fipa-contract-net",
                      conversation_id=conv, reply_with=script.new_id("cfp"),
                      reply_by=script.deadline(2.0), ontology="rendering",
                      content=_content(task=task, complexity=0.42, size=[64, 64]))
    proposals = {}
    for i, bidder in enumerate(bidders):
        script.wait(0.01 + 0.004 * i)
        if bidder == refuser:
            script.reply(cfp, "refuse", bidder, content=_content(reason="busy"))
        else:
            proposals[bidder] = script.reply(
                cfp, "propose", bidder, reply_with=script.new_id("prop"),
                content=_content(task=task, t_est=1.5 + i, credits=10 - i))
    script.wait(0.02)
    for bidder, proposal in proposals.items():
        verdict = "accept-proposal" if bidder == winner else "reject-proposal"
        script.send(verdict, "master", [bidder], protocol="fipa-contract-net",
                    conversation_id=conv, in_reply_to=proposal.reply_with,
                    reply_with=script.new_id("award"), ontology="rendering",
                    content=_content(task=task))
    script.wait(1.2)
    accept = next(m for _, m in reversed(script.sent) if m.performative == "accept-proposal")
    if fails:
        script.send("failure", winner, ["master"], protocol="fipa-contract-net",
                    conversation_id=conv, in_reply_to=accept.reply_with, ontology="rendering",
                    content=_content(task=task, reason="internal-error: render crashed"))
    else:
        script.send("inform", winner, ["master"], protocol="fipa-contract-net",
                    conversation_id=conv, in_reply_to=accept.reply_with, ontology="rendering",
                    content=_content(task=task, t_real=1.61, tile="sha256:9f2c..."))
    return conv


def platform_run(path: Path) -> Path:
    """A realistic platform run, every conversation closed and following its protocol."""
    agents = ["render-1", "render-2", "render-3"]
    with TraceScript(path) as script:
        for name in ["df", "blackboard", "repository", "master", *agents]:
            request(script, name, "ams", {"register": {"name": jid(name)}})
            script.wait(0.05)
        subscription = script.send("subscribe", "master", ["df"], protocol="fipa-subscribe",
                                   conversation_id=script.new_id("sub"),
                                   reply_with=script.new_id("sub"), ontology="fipa-agent-management",
                                   content=_content(search={"service": "render"}))
        script.reply(subscription, "agree", "df")
        for name in agents:
            request(script, name, "df", {"register": {"name": jid(name),
                                                      "services": [{"type": "render"}]}})
            script.reply(subscription, "inform", "df", content=_content(registered=jid(name)))
            script.wait(0.02)
        conv = script.new_id("search")
        ask = script.send("request", "master", ["df"], protocol="fipa-request",
                          conversation_id=conv, reply_with=script.new_id("rw"),
                          ontology="fipa-agent-management",
                          content=_content(search={"service": "render"}, max_results=10))
        script.reply(ask, "agree", "df")
        script.reply(ask, "inform", "df", content=_content(found=[jid(a) for a in agents]))
        script.wait(0.1)
        contract_net_round(script, task="task-1", bidders=agents, winner="render-2",
                           refuser="render-3")
        contract_net_round(script, task="task-2", bidders=agents, winner="render-1", fails=True)
        contract_net_round(script, task="task-2", bidders=["render-2", "render-3"],
                           winner="render-3")
        conv = script.new_id("query")
        ask = script.send("query-ref", "master", ["blackboard"], protocol="fipa-query",
                          conversation_id=conv, reply_with=script.new_id("q"),
                          ontology="blackboard", content=_content(work="w-1", fields=["t_real"]))
        script.reply(ask, "inform", "blackboard",
                     content=_content(rows=[["w-1", "task-1", 1.61], ["w-1", "task-2", 1.8]]))
        request(script, "render-1", "df", {"deregister": {"name": jid("render-1")}})
        cancel = script.send("cancel", "master", ["df"], protocol="fipa-subscribe",
                             conversation_id=subscription.conversation_id,
                             reply_with=script.new_id("cancel"), ontology="fipa-agent-management")
        script.reply(cancel, "inform", "df")
    return path


def many_messages(path: Path, count: int, *, agents: int = 12) -> Path:
    """About `count` messages: request/agree/inform rounds among `agents` agents."""
    names = [f"agent-{i}" for i in range(agents)]
    with TraceScript(path, latency=0.0005) as script:
        i = 0
        while len(script.sent) + 3 <= count:
            request(script, names[i % agents], names[(i * 7 + 1) % agents] if
                    (i * 7 + 1) % agents != i % agents else names[(i + 1) % agents],
                    {"job": i}, ontology="test")
            i += 1
        while len(script.sent) < count:
            script.send("inform", names[0], [names[1]], content=_content(n=len(script.sent)))
    return path


# Traces that break one rule each: name -> builder(path) returning (violation kind, the msg_id
# of the message it concerns, or "" for a line that is not a record).

def _clean_start(script: TraceScript) -> None:
    request(script, "render-1", "ams", {"register": {"name": jid("render-1")}})
    contract_net_round(script, task="t-0", bidders=["render-1", "render-2"], winner="render-1")


def _last_id(script: TraceScript) -> str:
    return script.sent[-1][0]


def _broken_request(script: TraceScript, **ask_fields) -> AclMessage:
    fields = {"protocol": "fipa-request", "conversation_id": script.new_id("bad"),
              "reply_with": script.new_id("rw"), "content": _content(action="x")}
    fields.update(ask_fields)
    return script.send("request", "master", ["df"], **fields)


def out_of_sequence(script: TraceScript) -> str:
    # request -> agree -> inform -> agree: the second agree comes after the conversation ended
    ask = _broken_request(script)
    script.reply(ask, "agree", "df")
    script.reply(ask, "inform", "df")
    script.reply(ask, "agree", "df")
    return _last_id(script)


def accept_without_proposal(script: TraceScript) -> str:
    # cfp -> {render-1: refuse}; master accepts the refusal anyway
    cfp = script.send("cfp", "master", ["render-1"], protocol="fipa-contract-net",
                      conversation_id=script.new_id("cnet"), reply_with=script.new_id("cfp"))
    refusal = script.reply(cfp, "refuse", "render-1", reply_with=script.new_id("ref"))
    script.send("accept-proposal", "master", ["render-1"], protocol="fipa-contract-net",
                conversation_id=cfp.conversation_id, in_reply_to=refusal.reply_with)
    return _last_id(script)


def missing_in_reply_to(script: TraceScript) -> str:
    ask = _broken_request(script)
    script.reply(ask, "agree", "df", in_reply_to="")
    missing = _last_id(script)
    script.reply(ask, "inform", "df")
    return missing


def wrong_in_reply_to(script: TraceScript) -> str:
    ask = _broken_request(script)
    script.reply(ask, "agree", "df")
    script.reply(ask, "inform", "df", in_reply_to="rw-nobody-sent")
    return _last_id(script)


def late_reply(script: TraceScript) -> str:
    cfp = script.send("cfp", "master", ["render-1"], protocol="fipa-contract-net",
                      conversation_id=script.new_id("cnet"), reply_with=script.new_id("cfp"),
                      reply_by=script.deadline(2.0))
    script.wait(3.0)
    script.reply(cfp, "refuse", "render-1")
    return _last_id(script)


def never_closed(script: TraceScript) -> str:
    ask = _broken_request(script)
    script.reply(ask, "agree", "df")
    return _last_id(script)


def unknown_protocol(script: TraceScript) -> str:
    ask = _broken_request(script, protocol="fipa-english-auction")
    first = _last_id(script)
    script.reply(ask, "inform", "df")
    return first


def no_conversation_id(script: TraceScript) -> str:
    script.send("query-ref", "master", ["blackboard"], protocol="fipa-query",
                reply_with=script.new_id("q"), content=_content(work="w-1"))
    return _last_id(script)


def protocol_changed(script: TraceScript) -> str:
    ask = _broken_request(script)
    script.reply(ask, "agree", "df", protocol="fipa-query")
    changed = _last_id(script)
    script.reply(ask, "inform", "df")
    return changed


BROKEN = {
    "out-of-sequence": out_of_sequence,
    "accept-without-proposal": accept_without_proposal,
    "missing-in-reply-to": missing_in_reply_to,
    "wrong-in-reply-to": wrong_in_reply_to,
    "late-reply": late_reply,
    "never-closed": never_closed,
    "unknown-protocol": unknown_protocol,
    "no-conversation-id": no_conversation_id,
    "protocol-changed": protocol_changed,
}
EXPECTED_KIND = {name: name for name in BROKEN} | {"accept-without-proposal": "out-of-sequence"}


def broken_trace(path: Path, name: str) -> str:
    """A clean start, then the exchange `name` that breaks one rule; its offending msg_id."""
    with TraceScript(path) as script:
        _clean_start(script)
        offending = BROKEN[name](script)
        request(script, "render-2", "ams", {"deregister": {"name": jid("render-2")}})
    return offending
