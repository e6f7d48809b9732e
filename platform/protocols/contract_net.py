"""fipa-contract-net (FIPA SC00029) and fipa-iterated-contract-net (SC00030): all transition
logic of these protocols lives here. One session per responder (the initiator keys them by
responder and checks each reply's in-reply-to against the reply-with it sent that responder).

    initiator: cfp -> responder: refuse | propose
    initiator: reject-proposal | accept-proposal (iterated: or a new cfp, next round)
    after accept: responder: inform | failure;  initiator may cancel -> inform | failure
"""

from magarro.platform.acl import Performative as P
from magarro.platform.protocols.table import Side, build_table

I, R = Side.INITIATOR, Side.RESPONDER
NAME = "fipa-contract-net"
ITERATED_NAME = "fipa-iterated-contract-net"

_MOVES = [
    ("START", I, P.CFP, "CFP_SENT"),
    ("CFP_SENT", R, P.PROPOSE, "PROPOSED"),
    ("CFP_SENT", R, P.REFUSE, "REFUSED"),
    ("PROPOSED", I, P.ACCEPT_PROPOSAL, "ACCEPTED"),
    ("PROPOSED", I, P.REJECT_PROPOSAL, "REJECTED"),
    ("ACCEPTED", R, P.INFORM, "DONE"),
    ("ACCEPTED", R, P.FAILURE, "FAILED"),
    ("ACCEPTED", I, P.CANCEL, "CANCELLING"),
    ("CANCELLING", R, P.INFORM, "CANCELLED"),
    ("CANCELLING", R, P.FAILURE, "CANCEL_FAILED"),
]
_TERMINALS = {"REFUSED", "REJECTED", "DONE", "FAILED", "CANCELLED", "CANCEL_FAILED"}
_WAITING = {"CFP_SENT", "ACCEPTED", "CANCELLING"}

TABLE = build_table(NAME, _MOVES, terminals=_TERMINALS, waiting_for_responder=_WAITING,
                    waiting_for_initiator={"PROPOSED"})

ITERATED_TABLE = build_table(ITERATED_NAME, [*_MOVES, ("PROPOSED", I, P.CFP, "CFP_SENT")],
                             terminals=_TERMINALS, waiting_for_responder=_WAITING,
                             waiting_for_initiator={"PROPOSED"})
