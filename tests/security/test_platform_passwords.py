"""Issue 11, item 1: the platform's accounts no longer have derivable passwords (`pw-<name>`).

The attack as the issue did it: log in as the AMS with `pw-ams` (then remove a live agent from
the DF), or as the Master with `pw-master-...` (then write the Blackboard). Now every platform
account's password is generated from the farm's secrets (magarro.platform.credentials), kept
owner-only in its state folder: the login fails, and re-registering the account in-band does not
take it over (the server answers conflict). Run on both servers; the secrets file is checked
without a server.
"""

from __future__ import annotations

import json
import os
import stat

import pytest

from magarro.platform.credentials import PlatformSecrets, SecretsError


@pytest.mark.slow
@pytest.mark.parametrize("service", ["ams", "df", "master", "blackboard"])
async def test_platform_account__old_derivable_password__login_refused(farm, connect, service):
    # stranger: log in (in-band register first, as SPADE's auto_register does) as the service
    # with pw-<local part> -> authentication fails; the service still answers
    jid = {"ams": farm.info.ams, "df": farm.info.df}.get(service) or farm.jids[service]
    local = jid.split("@")[0]
    for guess in (f"pw-{local}", f"pw-{service}"):
        with pytest.raises(ConnectionError, match="refused to authenticate"):
            await connect(local, guess)
    observer = await connect()
    reply = await observer.request(farm.info.ams, {"@type": "get-description"})
    assert reply["performative"] == "inform"


def test_platform_secrets__first_start__owner_only_file_of_random_secrets(tmp_path):
    secrets = PlatformSecrets.load_or_create(tmp_path / "state")
    assert stat.S_IMODE(secrets.path.stat().st_mode) == 0o600
    assert stat.S_IMODE(secrets.token_file.stat().st_mode) == 0o600
    assert stat.S_IMODE(secrets.path.parent.stat().st_mode) == 0o700
    assert secrets.token_file.read_text().strip() == secrets.join_token
    other = PlatformSecrets.load_or_create(tmp_path / "other")
    assert len({secrets.join_token, secrets.account_key, secrets.repository_key,
                other.join_token, other.account_key}) == 5
    password = secrets.password("ams@localhost")
    assert password != other.password("ams@localhost") and "pw-" not in password
    assert password != secrets.password("df@localhost")
    again = PlatformSecrets.load_or_create(tmp_path / "state")  # a restart keeps them
    assert again.password("ams@localhost") == password and again.join_token == secrets.join_token


def test_platform_secrets__file_readable_by_group__refused_with_the_fix(tmp_path):
    secrets = PlatformSecrets.load_or_create(tmp_path)
    os.chmod(secrets.path, 0o640)
    with pytest.raises(SecretsError, match=r"readable by others .*chmod 600"):
        PlatformSecrets.load_or_create(tmp_path)


def test_platform_secrets__malformed_file__refused_naming_the_fields(tmp_path):
    path = tmp_path / "secrets.json"
    path.write_text(json.dumps({"join-token": "short"}))
    os.chmod(path, 0o600)
    with pytest.raises(SecretsError, match="account-key, join-token, repository-key"):
        PlatformSecrets.load_or_create(tmp_path)
