"""Which Mitsuba variant renders: `llvm_ad_rgb` where a usable libLLVM (16 or newer) exists.

Order: an explicit request (option), then the `MAGARRO_VARIANT` environment variable, then
`llvm_ad_rgb` if drjit finds libLLVM >= 16 (older ones abort the process with "Cannot select
fminimum", docs/measured-facts.md#mitsuba-391-and-drjit-150), else `scalar_rgb` with one
warning. `cuda_ad_rgb` only when asked for, and only where a CUDA device exists.
"""

from __future__ import annotations

import os
import threading
import warnings

ENV = "MAGARRO_VARIANT"
SUPPORTED = ("llvm_ad_rgb", "scalar_rgb", "cuda_ad_rgb")
MIN_LLVM = 16

_lock = threading.Lock()
_warned = False


class VariantError(RuntimeError):
    """The requested variant does not exist or cannot run here."""


def select_variant(requested: str | None = None) -> str:
    """Select the variant in Mitsuba (once per process) and return its name.

    With no request and no environment variable, a variant already selected is kept.
    The first `import mitsuba` happens under the lock: two threads importing it at once (the
    first two works of a fresh farm) left one with a module without `variant` (issue 11, 9).
    """
    with _lock:
        import mitsuba as mi

        wanted = requested or os.environ.get(ENV) or None
        current = mi.variant()
        if wanted is None and current is not None:
            return current
        name = wanted or _automatic()
        if name not in SUPPORTED:
            raise VariantError(f"unsupported Mitsuba variant {name!r} (from "
                               f"{'the option' if requested else ENV}); choose one of {', '.join(SUPPORTED)}")
        if name != current:
            _check_usable(name)
            mi.set_variant(name)
        return name


def _automatic() -> str:
    global _warned
    reason = _llvm_problem()
    if reason is None:
        return "llvm_ad_rgb"
    if not _warned:
        warnings.warn(f"MAgarRO renders with the slow scalar_rgb variant: {reason}. Install libLLVM "
                      f"{MIN_LLVM} or newer (Debian: libllvm19) or set {ENV}.", RuntimeWarning, stacklevel=3)
        _warned = True
    return "scalar_rgb"


def _llvm_problem() -> str | None:
    import drjit as dr

    if not dr.has_backend(dr.JitBackend.LLVM):
        return "drjit found no libLLVM"
    version = tuple(dr.detail.llvm_version())
    if version[:1] < (MIN_LLVM,):
        return f"libLLVM {'.'.join(map(str, version))} is older than {MIN_LLVM}"
    return None


def _check_usable(name: str) -> None:
    import drjit as dr
    import mitsuba as mi

    if name not in mi.variants():
        raise VariantError(f"Mitsuba was built without the variant {name!r}")
    if name.startswith("llvm"):
        reason = _llvm_problem()
        if reason is not None:
            raise VariantError(f"variant {name!r} cannot run here: {reason}")
    if name.startswith("cuda") and not dr.has_backend(dr.JitBackend.CUDA):
        raise VariantError(f"variant {name!r} asked for, but no CUDA device or driver was found")
