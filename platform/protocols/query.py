"""fipa-query (FIPA SC00027), query-if and query-ref: all transition logic of this protocol
lives here.

    initiator: query-if | query-ref -> responder: refuse | agree | inform | failure
    after agree: inform | failure
"""

from magarro.platform.acl import Performative as P
from magarro.platform.protocols.table import Side, build_table

I, R = Side.INITIATOR, Side.RESPONDER
NAME = "fipa-query"

TABLE = build_table(NAME, [
    ("START", I, P.QUERY_IF, "QUERIED"),
    ("START", I, P.QUERY_REF, "QUERIED"),
    ("QUERIED", R, P.AGREE, "AGREED"),
    ("QUERIED", R, P.REFUSE, "REFUSED"),
    ("QUERIED", R, P.INFORM, "DONE"),
    ("QUERIED", R, P.FAILURE, "FAILED"),
    ("AGREED", R, P.INFORM, "DONE"),
    ("AGREED", R, P.FAILURE, "FAILED"),
], terminals={"REFUSED", "DONE", "FAILED"}, waiting_for_responder={"QUERIED", "AGREED"})
