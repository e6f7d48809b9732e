"""fipa-request (FIPA SC00026), with the cancel meta-protocol: all transition logic of this
protocol lives here.

    initiator: request -> responder: refuse | agree | inform | failure (| not-understood)
    after agree: inform | failure;  initiator may cancel -> inform (cancelled) | failure
"""

from magarro.platform.acl import Performative as P
from magarro.platform.protocols.table import Side, build_table

I, R = Side.INITIATOR, Side.RESPONDER
NAME = "fipa-request"

TABLE = build_table(NAME, [
    ("START", I, P.REQUEST, "REQUESTED"),
    ("REQUESTED", R, P.AGREE, "AGREED"),
    ("REQUESTED", R, P.REFUSE, "REFUSED"),
    ("REQUESTED", R, P.INFORM, "DONE"),  # an immediate result needs no agree
    ("REQUESTED", R, P.FAILURE, "FAILED"),
    ("AGREED", R, P.INFORM, "DONE"),
    ("AGREED", R, P.FAILURE, "FAILED"),
    ("REQUESTED", I, P.CANCEL, "CANCELLING"),
    ("AGREED", I, P.CANCEL, "CANCELLING"),
    ("CANCELLING", R, P.INFORM, "CANCELLED"),
    ("CANCELLING", R, P.FAILURE, "CANCEL_FAILED"),
], terminals={"REFUSED", "DONE", "FAILED", "CANCELLED", "CANCEL_FAILED"},
   waiting_for_responder={"REQUESTED", "AGREED", "CANCELLING"})
