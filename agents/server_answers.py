"""Whether an XMPP server answers where a client is pointed, told within `CONNECT_TIMEOUT_S`.

It is the first thing a `RenderClient` does; `magarro render --xmpp` asks it before importing
the platform's modules (SPADE, slixmpp, aiohttp: 1.3 s on a quiet machine, about 9 s at load 8),
so that an address with nothing there is said in seconds whatever the load.
"""

from __future__ import annotations

import asyncio

from magarro.platform.launcher import PlatformError
from magarro.platform.xmpp_server import ServerError, wait_until_answering

CONNECT_TIMEOUT_S = 3.0


async def require_server(host: str, port: int) -> None:
    """Returns once host:port accepts TCP connections; PlatformError naming it after
    `CONNECT_TIMEOUT_S` seconds without."""
    try:
        await asyncio.to_thread(wait_until_answering, host, port, CONNECT_TIMEOUT_S)
    except ServerError:
        raise PlatformError(f"no XMPP server answers at {host}:{port} (waited "
                            f"{CONNECT_TIMEOUT_S:g} s)") from None
