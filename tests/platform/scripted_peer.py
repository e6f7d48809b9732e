"""A misbehaving FIPA counterpart in its own OS process, for conformance tests over real XMPP.

    python scripted_peer.py JID PASSWORD PORT MODE OUT [SCRIPT]

It is a plain SPADE agent that speaks ACL through the codec only (no protocol tables, no
FipaAgent): every message it receives is appended to OUT as one JSON line, and it answers as MODE
says (`refuse`, `not-understood`, `out-of-sequence`, `silent`, `undecodable`, `wrong-in-reply-to`,
`propose-then-fail`, `propose-late`), or, in mode `send`, sends the messages of the JSON file
SCRIPT (a list of AclMessage fields, `"to"` for receivers) and records the answers. It writes
`{"ready": true}` to OUT once connected and runs until killed.
"""

import asyncio
import json
import sys

from spade.agent import Agent

from magarro.platform.acl import AclMessage, Performative as P
from magarro.platform.codec import from_spade, to_spade


class Peer(Agent):
    def __init__(self, jid, password, port, mode, out, script):
        super().__init__(jid, password, port=port)
        self.mode, self.out, self.script = mode, out, script
        self.pending = set()

    def write(self, record):
        with open(self.out, "a") as file:
            file.write(json.dumps(record) + "\n")

    async def send_acl(self, msg):
        for copy in to_spade(msg.replace(sender=str(self.jid.bare)), "peer-" + msg.performative):
            copy.prepare(self.client).send()
            self.write({"sent": str(msg.performative), "to": str(copy.to)})

    def dispatch(self, spade_msg):
        acl = from_spade(spade_msg).acl
        self.write({"performative": str(acl.performative), "content": acl.content,
                    "conversation_id": acl.conversation_id, "in_reply_to": acl.in_reply_to})
        task = asyncio.ensure_future(self.answer(acl))
        self.pending.add(task)  # asyncio keeps only weak references to tasks
        task.add_done_callback(self.pending.discard)
        return [task]

    async def answer(self, msg):
        try:
            await self._answer(msg)
        except Exception as error:  # noqa: BLE001 (recorded for the test to see)
            self.write({"error": repr(error)})

    async def _answer(self, msg):
        if msg.performative is P.NOT_UNDERSTOOD:
            return
        mode = self.mode
        if mode == "refuse":
            await self.send_acl(msg.reply(P.REFUSE))
        elif mode == "not-understood":
            await self.send_acl(msg.reply(P.NOT_UNDERSTOOD))
        elif mode == "out-of-sequence":
            await self.send_acl(msg.reply(P.PROPOSE, content='{"@type":"answer","n":1}'))
        elif mode == "undecodable":
            await self.send_acl(msg.reply(P.INFORM, content="{not json"))
        elif mode == "wrong-in-reply-to":
            await self.send_acl(msg.reply(P.INFORM).replace(in_reply_to="bogus"))
        elif mode == "propose-then-fail":
            if msg.performative is P.CFP:
                await self.send_acl(msg.reply(P.PROPOSE, content='{"@type":"answer","n":1}',
                                              reply_with="p1"))
            elif msg.performative is P.ACCEPT_PROPOSAL:
                await self.send_acl(msg.reply(P.FAILURE))
        elif mode == "propose-late":
            if msg.performative is P.CFP:
                await asyncio.sleep(1.0)
                await self.send_acl(msg.reply(P.PROPOSE, content='{"@type":"answer","n":1}'))

    async def setup(self):
        self.write({"ready": True})


async def main():
    jid, password, port, mode, out = sys.argv[1:6]
    script = json.load(open(sys.argv[6])) if len(sys.argv) > 6 else []
    peer = Peer(jid, password, int(port), mode, out, script)
    await peer.start(auto_register=True)
    for fields in script:
        fields = dict(fields)
        await asyncio.sleep(fields.pop("delay", 0.05))
        receivers = tuple(fields.pop("to"))
        await peer.send_acl(AclMessage(receivers=receivers, **fields))
    while True:
        await asyncio.sleep(3600)


if __name__ == "__main__":
    asyncio.run(main())
