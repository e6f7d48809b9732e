"""Upload credentials (agents/upload_credentials.py) and the join-token parameter, without a
server: bound to one agent, unforgeable without the key, void once the agent is not admitted."""

from __future__ import annotations

import pytest

from magarro.agents.upload_credentials import UploadCredentials
from magarro.platform.acl import AclMessage, Performative
from magarro.platform.admission import JOIN_TOKEN_PARAM, join_token_of

KEY = "k" * 43


class Admitted:
    def __init__(self, *names: str) -> None:
        self.names = set(names)

    def admitted(self, jid: str) -> bool:
        return jid.split("/")[0] in self.names


def test_upload_credential__issued_to_an_admitted_agent__names_it_until_it_leaves():
    admission = Admitted("render-1@localhost")
    credentials = UploadCredentials(KEY, admission)
    credential = credentials.issue("render-1@localhost/resource")
    assert credentials.holder(credential) == "render-1@localhost"
    admission.names.clear()  # gone from the AMS
    assert credentials.holder(credential) is None


@pytest.mark.parametrize("tamper", [
    lambda c: c.replace("render-1", "render-2", 1),        # another agent's name, same MAC
    lambda c: c[:-1] + ("0" if c[-1] != "0" else "1"),     # a MAC one digit off
    lambda c: "",
    lambda c: c.split(":")[0],                              # no MAC at all
])
def test_upload_credential__tampered__refused(tamper):
    credentials = UploadCredentials(KEY, Admitted("render-1@localhost", "render-2@localhost"))
    assert credentials.holder(tamper(credentials.issue("render-1@localhost"))) is None


def test_upload_credential__another_farms_key__refused():
    ours = UploadCredentials(KEY, Admitted("render-1@localhost"))
    theirs = UploadCredentials("t" * 43)
    assert ours.holder(theirs.issue("render-1@localhost")) is None


def test_join_token_of__user_parameter_any_case__found_and_absent_is_none():
    msg = AclMessage(performative=Performative.REQUEST, user_params=(("x-JOIN-token", "T"),))
    assert join_token_of(msg.user_params) == "T"
    assert join_token_of((("X-other", "T"),)) is None
    assert JOIN_TOKEN_PARAM == "X-join-token"
