"""A render agent's first-start benchmark: its initial computational power V_cp.

The benchmark is the Cornell box at 64 x 64 pixels, 64 samples per pixel, depth 8 (262,144
samples), rendered once to compile its kernels and then `RUNS` times; the fastest run counts
(the others measure the machine's other load, not its power).

**V_cp = 1 is the reference machine**: one core of the project's development machine with the
`llvm_ad_rgb` variant, which renders the benchmark in `REFERENCE_SECONDS` = 0.15 s (about 1.75
Msamples per second; docs/measured-facts.md#mitsuba-391-and-drjit-150: 1.7-1.9). An agent
whose benchmark takes 0.075 s has V_cp = 2. Task costs on the Blackboard are seconds of that
machine.

The result is cached under the cache folder by (variant, threads), one small JSON file each
(`benchmark-<variant>-t<threads>.json`), so an agent restarted by its supervisor does not render
it again; a file that does not parse or names another benchmark is measured again.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from magarro.agents.adaptation import vcp_from_benchmark

REFERENCE_SECONDS = 0.15
WIDTH = HEIGHT = 64
SPP = 64
MAX_DEPTH = 8
RUNS = 3
FORMAT = 1
BENCHMARK = f"cornell {WIDTH}x{HEIGHT} {SPP} spp depth {MAX_DEPTH}"


@dataclass(frozen=True, kw_only=True)
class BenchmarkResult:
    variant: str
    threads: int
    seconds: float
    vcp: float
    reference_seconds: float = REFERENCE_SECONDS
    benchmark: str = BENCHMARK
    format: int = FORMAT
    cached: bool = False


def default_cache_dir() -> Path:
    from magarro.render.cache import cache_root

    return cache_root()


def cache_path(cache_dir: Path, variant: str, threads: int) -> Path:
    return Path(cache_dir) / f"benchmark-{variant}-t{int(threads)}.json"


def read_cached(path: Path, *, variant: str, threads: int) -> BenchmarkResult | None:
    """The cached result at `path` if it is this benchmark's, for this variant and threads."""
    try:
        data = json.loads(Path(path).read_text())
        result = BenchmarkResult(**{k: data[k] for k in ("variant", "threads", "seconds", "vcp",
                                                          "reference_seconds", "benchmark",
                                                          "format")}, cached=True)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if (result.variant, result.threads, result.benchmark, result.format) != \
            (variant, int(threads), BENCHMARK, FORMAT) or result.reference_seconds != REFERENCE_SECONDS:
        return None
    if not (isinstance(result.seconds, (int, float)) and result.seconds > 0):
        return None
    return result


def write_cached(path: Path, result: BenchmarkResult) -> None:
    """Writes atomically (temporary file, then rename): a crash leaves no half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {k: v for k, v in asdict(result).items() if k != "cached"}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record, sort_keys=True))
    os.replace(tmp, path)


def measure(*, variant: str | None = None, runs: int = RUNS, width: int = WIDTH,
            height: int = HEIGHT, spp: int = SPP) -> tuple[str, float]:
    """(variant, fastest seconds) of the benchmark render. Blocking: call it from a thread."""
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    scene = load_scene("cornell", width=width, height=height,
                       baseline=Baseline(spp=spp, max_depth=MAX_DEPTH), variant=variant)
    scene.render(spp=spp, max_depth=MAX_DEPTH, seed=0)  # compiles the kernels
    best = float("inf")
    for run in range(max(1, runs)):
        started = time.perf_counter()
        scene.render(spp=spp, max_depth=MAX_DEPTH, seed=run + 1)
        best = min(best, time.perf_counter() - started)
    return scene.variant, best


def benchmark(*, variant: str, threads: int, cache_dir: Path | None = None,
              measure_fn=measure) -> BenchmarkResult:
    """The cached benchmark of (variant, threads), measured and cached when missing. `variant`
    is the one the agent renders with (magarro.render.variant.select_variant). Blocking."""
    path = cache_path(cache_dir or default_cache_dir(), variant, threads)
    cached = read_cached(path, variant=variant, threads=threads)
    if cached is not None:
        return cached
    measured_variant, seconds = measure_fn(variant=variant)
    result = BenchmarkResult(variant=measured_variant, threads=int(threads), seconds=seconds,
                             vcp=vcp_from_benchmark(seconds, REFERENCE_SECONDS))
    try:
        write_cached(path, result)
    except OSError:
        pass  # a read-only cache folder: measure again next time
    return result
