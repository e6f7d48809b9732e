"""One module per `magarro` command: `render` (with `render_local` and `render_farm`, its two
paths), `serve`, `agent`, `submit`, `status`, `control` (cancel, pause, resume, retry), `upgrade`
and `cache`; `farm_connection` is what the queue's commands share. The table of commands is
`magarro.agents.cli.COMMAND_MODULES`.

Each command module exposes `register(subparsers)`, which must stay cheap (no Mitsuba, SPADE or
aiohttp import at module top: `magarro --help` loads every one).
"""
