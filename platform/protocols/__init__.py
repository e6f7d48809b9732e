"""FIPA interaction protocols as pure state tables (no SPADE import).

`table_for(name)` gives the `ProtocolTable` of a protocol by its FIPA name: fipa-request
(SC00026), fipa-query (SC00027), fipa-contract-net (SC00029), fipa-iterated-contract-net
(SC00030), fipa-subscribe (SC00035). The engine (tables, sessions) is in
`magarro.platform.protocols.table`; the conversations above it, fed messages and clock values
with no I/O, are `dialogue.DialogueInitiator` (request, query, subscribe),
`contract_net_initiator.ContractNetInitiator` (both phases, iterated too) and
`responder.ResponderSessions` (every protocol's responder). Traces are replayed against the same
tables by `magarro.platform.trace_check`.
"""

from magarro.platform.protocols import contract_net, query, request, subscribe
from magarro.platform.protocols.table import ProtocolTable

PROTOCOLS: dict[str, ProtocolTable] = {
    t.name: t for t in (request.TABLE, query.TABLE, contract_net.TABLE,
                        contract_net.ITERATED_TABLE, subscribe.TABLE)
}


class UnknownProtocol(KeyError):
    def __str__(self) -> str:
        return f"unknown protocol {self.args[0]!r} (known: {', '.join(sorted(PROTOCOLS))})"


def table_for(name: str) -> ProtocolTable:
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise UnknownProtocol(name) from None
