"""A platform's secrets: generated once, kept owner-only in its state folder (docs/security.md).

    secrets = PlatformSecrets.load_or_create(state_dir)   # <state_dir>/secrets.json, mode 0600
    secrets.password(jid)        # the XMPP password of one of the platform's own accounts
    secrets.join_token           # what an agent presents to the AMS to be admitted
    secrets.repository_key       # the Model Repository's key for upload credentials

Three independent 256-bit random values (`secrets.token_urlsafe(32)`):
- `account-key`: each platform account's password is HMAC-SHA256(account-key, bare JID), so the
  passwords of accounts with random names (the Master, the Blackboard...) need no table, the
  fixed ones (`ams@`, `df@`) stay the same across restarts on a persistent server (Prosody), and
  knowing one password tells nothing about another or about the key;
- `join-token`: the farm's admission secret (`magarro serve` prints it);
- `repository-key`: signs the per-agent upload credentials the Repository issues.

The file is created atomically (written to a private temporary file, then hard-linked into place,
so two processes starting at once agree on one set), and refused when its mode lets anyone but
its owner read it, like ssh does with a private key. The folder it is in is created 0700.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

SECRETS_FILE = "secrets.json"
TOKEN_FILE = "join-token"
_FIELDS = ("account-key", "join-token", "repository-key")


class SecretsError(RuntimeError):
    """The secrets file cannot be read, is malformed, or is readable by others."""


def new_secret() -> str:
    return secrets.token_urlsafe(32)


def same_secret(presented: str | None, expected: str) -> bool:
    """Constant-time comparison (no timing oracle on the token)."""
    return bool(presented) and hmac.compare_digest(presented.encode(), expected.encode())


def _check_private(path: Path) -> None:
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SecretsError(f"{path} is readable by others (mode {stat.filemode(mode)}): "
                           f"chmod 600 {path}, or remove it to make new secrets")


def write_private(path: Path, text: str) -> bool:
    """Writes `text` to `path` with mode 0600 unless `path` exists; True when written here."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())
        try:
            os.link(temporary, path)  # fails if another process made it first: theirs wins
        except FileExistsError:
            return False
        return True
    finally:
        temporary.unlink(missing_ok=True)


def read_private(path: Path) -> str:
    """The text of an owner-only file; SecretsError if others may read it."""
    try:
        _check_private(path)
        return path.read_text().strip()
    except OSError as error:
        raise SecretsError(f"cannot read {path}: {error.strerror}") from None


@dataclass(frozen=True, kw_only=True, slots=True)
class PlatformSecrets:
    account_key: str
    join_token: str
    repository_key: str
    path: Path | None = None

    @classmethod
    def generate(cls) -> PlatformSecrets:
        return cls(account_key=new_secret(), join_token=new_secret(),
                   repository_key=new_secret())

    @classmethod
    def load_or_create(cls, folder: Path | str) -> PlatformSecrets:
        """The secrets in `folder` (made on first use), and `folder/join-token` beside them
        (the token alone, for `--token-file`)."""
        path = Path(folder) / SECRETS_FILE
        if not path.exists():
            fresh = cls.generate()
            write_private(path, json.dumps({"account-key": fresh.account_key,
                                            "join-token": fresh.join_token,
                                            "repository-key": fresh.repository_key}) + "\n")
        try:
            data = json.loads(read_private(path))
        except ValueError:
            raise SecretsError(f"{path} is not a JSON object of {', '.join(_FIELDS)}") from None
        if not isinstance(data, dict) or not all(
                isinstance(data.get(k), str) and len(data[k]) >= 32 for k in _FIELDS):
            raise SecretsError(f"{path} must hold {', '.join(_FIELDS)}, each a string of at "
                               "least 32 characters")
        loaded = cls(account_key=data["account-key"], join_token=data["join-token"],
                     repository_key=data["repository-key"], path=path)
        token_file = path.with_name(TOKEN_FILE)
        if not token_file.exists():
            write_private(token_file, loaded.join_token + "\n")
        return loaded

    def password(self, jid: str) -> str:
        """The password of the platform's own account `jid` (bare JID)."""
        name = jid.split("/", 1)[0].lower()
        return hmac.new(self.account_key.encode(), b"xmpp-account:" + name.encode(),
                        hashlib.sha256).hexdigest()

    @property
    def token_file(self) -> Path | None:
        return None if self.path is None else self.path.with_name(TOKEN_FILE)


def read_token(*, token: str | None, token_file: Path | str | None, env: str) -> str | None:
    """The join token from `--token`, `--token-file` (owner-only) or the environment `env`."""
    if token and token_file:
        raise SecretsError("give --token or --token-file, not both")
    if token_file:
        text = read_private(Path(token_file))
        if not text:
            raise SecretsError(f"{token_file} is empty")
        return text
    return token or os.environ.get(env) or None
