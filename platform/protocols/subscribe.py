"""fipa-subscribe (FIPA SC00035) with cancel: all transition logic of this protocol lives here.

    initiator: subscribe -> responder: refuse | agree | failure (| inform, agreeing implicitly)
    subscribed: inform* (notifications) | failure;  initiator: cancel -> inform | failure
"""

from magarro.platform.acl import Performative as P
from magarro.platform.protocols.table import Side, build_table

I, R = Side.INITIATOR, Side.RESPONDER
NAME = "fipa-subscribe"

TABLE = build_table(NAME, [
    ("START", I, P.SUBSCRIBE, "SUBSCRIBING"),
    ("SUBSCRIBING", R, P.AGREE, "SUBSCRIBED"),
    ("SUBSCRIBING", R, P.REFUSE, "REFUSED"),
    ("SUBSCRIBING", R, P.FAILURE, "FAILED"),
    ("SUBSCRIBING", R, P.INFORM, "SUBSCRIBED"),
    ("SUBSCRIBED", R, P.INFORM, "SUBSCRIBED"),
    ("SUBSCRIBED", R, P.FAILURE, "FAILED"),
    ("SUBSCRIBING", I, P.CANCEL, "CANCELLING"),
    ("SUBSCRIBED", I, P.CANCEL, "CANCELLING"),
    ("CANCELLING", R, P.INFORM, "CANCELLED"),
    ("CANCELLING", R, P.FAILURE, "CANCEL_FAILED"),
], terminals={"REFUSED", "FAILED", "CANCELLED", "CANCEL_FAILED"},
   waiting_for_responder={"SUBSCRIBING", "CANCELLING"})
