"""Checks of `magarro render` and `magarro serve` options, before anything starts (issue 11, 18).

`check_render(args)` and `check_serve(args)` raise `OptionError` with every problem found, each
naming the option, the value and the limit; they start no process, load no scene and write
nothing but a probe file in the output folder (removed at once). The limits:

- counts (`--agents`, `--threads`, `--tasks`, `--spp`, `--max-depth`, `--min-size`, ...) are
  whole numbers in a stated range; `--timeout` a positive, finite number of seconds;
- `--agents`: each render agent is one OS process with Mitsuba loaded (240-280 MB resident
  measured here with the built-in scenes; `AGENT_BYTES` leaves room for a larger scene), so at
  most as many as the available memory holds, and at most `AGENTS_PER_CORE` per core (more only
  queue for the same cores);
- `--width` x `--height`: the image passes through buffers of about `BYTES_PER_PIXEL` per pixel
  (importance map, film, composition, EXR and PNG), which must fit in the available memory;
  `--spp` times the pixels of one render must stay below 2^32 (Mitsuba's wavefront limit);
- `-o`: `.png` or `.exr` (both are written, side by side), in a folder this process may write;
- `--require-tag` only with `--xmpp` (the agents a render starts advertise no tags);
- `--band`, `--seed`, `--min-size` only with `--local` (`LOCAL_ONLY`): through the agents the
  work's rules choose each task's band, the Master each task's seed and the Analyst the
  partition, so a value given there would be ignored; it is refused instead, naming the flag.

Memory is `MemAvailable` of /proc/meminfo (the kernel's estimate of what can be allocated
without swapping), else the physical memory.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from magarro.ontology.rendering import MAX_TASKS as ONTOLOGY_MAX_TASKS

RULE_SETS = ("samples", "paper")   # `magarro render --rules`: a rule set's name, or a rule file

AGENT_BYTES = 400 * 2**20     # a render agent with Mitsuba and a scene loaded
AGENTS_PER_CORE = 4
BYTES_PER_PIXEL = 64
# The ranges of the magarro-rendering ontology: a value beyond them would fail only when the
# first message carrying it is decoded, after the farm started.
MAX_SIDE = 65536
MAX_SPP = 1 << 20
MAX_DEPTH = 1024
MAX_TASKS = ONTOLOGY_MAX_TASKS
WAVEFRONT_LIMIT = 2**32
OUTPUT_SUFFIXES = (".png", ".exr")

# (flag, default of --local, what it sets), and why the farm path cannot take it.
LOCAL_ONLY = (
    ("--band", 2, "interpolation band in pixels"),
    ("--seed", 0, "seed of the tasks' samples"),
    ("--min-size", 8, "smallest task side in pixels"),
)
_FARM_DECIDES = {
    "--band": "each task's band is chosen by the work's rules (Ibs; none with --rules samples)",
    "--seed": "the Master gives each task and attempt its own seed",
    "--min-size": "the Analyst partitions the image with its own smallest side",
}


class OptionError(ValueError):
    """One or more options out of range; the message has one line per problem."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = tuple(problems)


def available_memory() -> int:
    """Bytes that can be allocated now without swapping (the kernel's MemAvailable)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


class _Checks:
    def __init__(self) -> None:
        self.problems: list[str] = []

    def whole(self, name: str, value, low: int, high: int | None = None) -> bool:
        if value is None:
            return True
        if high is not None and not low <= value <= high:
            self.problems.append(f"{name} {value}: expected a whole number from {low} to {high}")
            return False
        if value < low:
            self.problems.append(f"{name} {value}: expected at least {low}")
            return False
        return True

    def raise_any(self) -> None:
        if self.problems:
            raise OptionError(self.problems)


def _check_agents(c: _Checks, agents, threads, *, memory: int, cores: int, least: int) -> None:
    most = max(1, min(AGENTS_PER_CORE * cores, memory // AGENT_BYTES))
    if agents is not None and agents > most:
        c.problems.append(
            f"--agents {agents}: at most {most} on this machine ({cores} cores, {_gib(memory)} "
            f"available, about {_gib(AGENT_BYTES)} per agent process)")
    elif agents is not None and agents < least:
        c.problems.append(f"--agents {agents}: at least {least} (without --xmpp the farm "
                          "started for this work has no other render agent)")
    else:
        c.whole("--agents", agents, 0)
    c.whole("--threads", threads, 1, 4096)


def local_only_problems(args) -> list[str]:
    """One line for each `LOCAL_ONLY` flag given: through the agents it would be ignored."""
    return [f"{flag} {value}: only with --local; through the agents {_FARM_DECIDES[flag]}"
            for flag, _, _ in LOCAL_ONLY
            if (value := getattr(args, flag[2:].replace("-", "_"), None)) is not None]


def local_setting(args, flag: str) -> int:
    """The value of a `LOCAL_ONLY` flag for `--local`: given, or its default."""
    value = getattr(args, flag[2:].replace("-", "_"), None)
    return value if value is not None else next(d for f, d, _ in LOCAL_ONLY if f == flag)


def check_render(args, *, memory: int | None = None, cores: int | None = None) -> None:
    """Every numeric option, the image size against memory, and the output path."""
    memory = available_memory() if memory is None else memory
    cores = cores or os.cpu_count() or 1
    c = _Checks()
    if not getattr(args, "local", False):
        c.problems.extend(local_only_problems(args))
    # Without --xmpp the farm is this work's only one: it needs an agent to render.
    _check_agents(c, args.agents, args.threads, memory=memory, cores=cores,
                  least=0 if args.xmpp else 1)
    sides_ok = c.whole("--width", args.width, 1, MAX_SIDE) & \
        c.whole("--height", args.height, 1, MAX_SIDE)
    spp_ok = c.whole("--spp", args.spp, 1, MAX_SPP)
    depth = args.max_depth
    if depth is not None and (depth == 0 or not -1 <= depth <= MAX_DEPTH):
        c.problems.append(f"--max-depth {depth}: expected 1 to {MAX_DEPTH}, or -1 "
                          "(no limit)")
    c.whole("--tasks", args.tasks, 1, MAX_TASKS)
    c.whole("--min-size", getattr(args, "min_size", None), 1, MAX_SIDE)
    c.whole("--band", getattr(args, "band", None), 0, 1024)
    c.whole("--reference-spp", getattr(args, "reference_spp", None), 1, MAX_SPP)
    timeout = getattr(args, "timeout", None)
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        c.problems.append(f"--timeout {timeout}: expected a positive number of seconds")
    if args.width and args.height and args.width > 0 and args.height > 0:
        pixels = args.width * args.height
        need = pixels * BYTES_PER_PIXEL
        if need > memory:
            c.problems.append(
                f"--width {args.width} --height {args.height}: {pixels:,} pixels need about "
                f"{_gib(need)} ({BYTES_PER_PIXEL} bytes per pixel), this machine has "
                f"{_gib(memory)} available")
        elif sides_ok and spp_ok and args.spp and pixels * args.spp >= WAVEFRONT_LIMIT:
            c.problems.append(
                f"--spp {args.spp} at {args.width}x{args.height}: {pixels * args.spp:,} samples "
                f"in one render, Mitsuba's limit is {WAVEFRONT_LIMIT:,}")
    if args.rules is not None and str(args.rules) not in RULE_SETS \
            and not Path(args.rules).is_file():
        c.problems.append(f"--rules {args.rules}: no such file (nor a rule set: "
                          f"{', '.join(RULE_SETS)})")
    for flag, value in (("--time", getattr(args, "time_budget", None)),
                        ("--target-error", getattr(args, "target_error", None))):
        if value is not None and not (math.isfinite(value) and 0 < value < 1e7):
            c.problems.append(f"{flag} {value}: expected a positive number")
    if getattr(args, "reference", None) is not None and not Path(args.reference).is_file():
        c.problems.append(f"--reference {args.reference}: no such file")
    if args.xmpp:
        from magarro.platform.launcher import PlatformError, parse_xmpp_address
        try:
            parse_xmpp_address(args.xmpp)
        except PlatformError as error:
            c.problems.append(str(error))
    elif getattr(args, "require_tag", None):   # the work would wait for ever
        c.problems.append(f"--require-tag {' '.join(args.require_tag)}: needs --xmpp (the "
                          "agents this render starts advertise no tags)")
    c.problems.extend(_output_problems(Path(args.output)))
    if args.state is not None:
        c.problems.extend(_folder_problems(f"--state {args.state}:", Path(args.state)))
    c.raise_any()


def check_serve(args, *, memory: int | None = None, cores: int | None = None) -> None:
    memory = available_memory() if memory is None else memory
    c = _Checks()
    _check_agents(c, args.agents, args.threads, memory=memory,
                  cores=cores or os.cpu_count() or 1, least=0)
    if args.rules is not None and not Path(args.rules).is_file():
        c.problems.append(f"--rules {args.rules}: no such file")
    if args.state is not None:
        c.problems.extend(_folder_problems(f"--state {args.state}:", Path(args.state)))
    c.raise_any()


def output_paths(output: Path) -> tuple[Path, Path]:
    """(PNG, EXR) for `-o`: `x.png` or `x.exr` names both, side by side."""
    return output.with_suffix(".png"), output.with_suffix(".exr")


def _output_problems(output: Path) -> list[str]:
    if output.suffix.lower() not in OUTPUT_SUFFIXES:
        return [f"-o {output}: MAgarRO writes PNG (sRGB) and EXR (linear) images; name the "
                f"output .png or .exr, not {output.suffix or 'without an extension'}"]
    return _folder_problems(f"-o {output}:", output.parent if str(output.parent) else Path("."))


def _folder_problems(label: str, folder: Path) -> list[str]:
    """A folder that exists (or can be made) and that this process can write a file in."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return [f"{label} {existing} is not a folder"]
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".magarro-probe-"):
            pass
    except OSError as error:
        return [f"{label} cannot write in {existing} ({error.strerror or error})"]
    return []
