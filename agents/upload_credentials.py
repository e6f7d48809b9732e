"""Upload credentials of the Model Repository (docs/security.md).

The Repository agent issues one credential to each admitted agent that asks where its blobs are
(the `repository-query`, answered in the ACL parameter `X-upload-credential` of the inform, so it
never appears in the trace, which records contents). A credential is
`<bare JID>:<hex HMAC-SHA256(repository key, "upload:" + JID)>`: stateless (one key in the farm's
secrets), bound to one agent, and worth nothing once that agent is no longer admitted. The HTTP
blob server (magarro.agents.blob_store) takes PUT and POST only with `Authorization: Bearer
<credential>`.
"""

from __future__ import annotations

import hashlib
import hmac

UPLOAD_CREDENTIAL_PARAM = "X-upload-credential"


def upload_credential_of(message) -> str | None:
    """The upload credential an ACL message (the Repository's inform) carries, if any."""
    for name, value in getattr(message, "user_params", ()) or ():
        if name.lower() == UPLOAD_CREDENTIAL_PARAM.lower():
            return value
    return None


class UploadCredentials:
    """Per-agent upload credentials, `<bare JID>:<hex HMAC-SHA256(key, JID)>`: stateless (one
    key), bound to one agent, and worth nothing once that agent is no longer admitted
    (`admission`, the AMS; None: any valid credential)."""

    def __init__(self, key: str, admission=None) -> None:
        if len(key) < 32:
            raise ValueError("the repository key must have at least 32 characters")
        self._key = key.encode()
        self.admission = admission

    def _mac(self, jid: str) -> str:
        return hmac.new(self._key, b"upload:" + jid.encode(), hashlib.sha256).hexdigest()

    def issue(self, jid: str) -> str:
        name = jid.split("/", 1)[0]
        return f"{name}:{self._mac(name)}"

    def may_hold(self, jid: str) -> bool:
        """Whether `jid` may hold a credential now (it is admitted)."""
        return self.admission is None or self.admission.admitted(jid)

    def holder(self, credential: str | None) -> str | None:
        """The agent a valid credential belongs to, if it is admitted now; else None."""
        if not credential:
            return None
        name, _, mac = credential.strip().rpartition(":")
        if not name or not hmac.compare_digest(mac.encode(), self._mac(name).encode()):
            return None
        return name if self.may_hold(name) else None
