"""Error against a reference: relMSE (with epsilon), RMSE and FLIP (NVIDIA's, HDR mode)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

RELMSE_EPSILON = 1e-2


@dataclass(frozen=True)
class ErrorReport:
    relmse: float
    rmse: float
    flip: float | None

    def as_dict(self) -> dict:
        return asdict(self)


def relmse(reference: np.ndarray, test: np.ndarray, *, epsilon: float = RELMSE_EPSILON) -> float:
    """Mean of (test - ref)^2 / (ref^2 + epsilon) over pixels and channels; finite for black refs."""
    ref, out = _pair(reference, test)
    if epsilon <= 0:
        raise ValueError(f"epsilon must be > 0, got {epsilon}")
    return float(np.mean((out - ref) ** 2 / (ref ** 2 + epsilon)))


def rmse(reference: np.ndarray, test: np.ndarray) -> float:
    ref, out = _pair(reference, test)
    return float(np.sqrt(np.mean((out - ref) ** 2)))


def flip(reference: np.ndarray, test: np.ndarray) -> float:
    """Mean HDR-FLIP error (0 equal, 1 worst); 0 for two all-black images."""
    import flip_evaluator

    ref, out = _pair(reference, test)
    ref, out = np.maximum(ref, 0).astype(np.float32), np.maximum(out, 0).astype(np.float32)
    if not ref.any() and not out.any():
        return 0.0
    _, mean, _ = flip_evaluator.evaluate(ref, out, "HDR", applyMagma=False)
    return float(mean)


def error_report(reference: np.ndarray, test: np.ndarray, *, with_flip: bool = True) -> ErrorReport:
    return ErrorReport(relmse=relmse(reference, test), rmse=rmse(reference, test),
                       flip=flip(reference, test) if with_flip else None)


def _pair(reference: np.ndarray, test: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.asarray(reference, dtype=np.float64)[..., :3]
    out = np.asarray(test, dtype=np.float64)[..., :3]
    if ref.shape != out.shape:
        raise ValueError(f"reference {ref.shape} and image {out.shape} differ in shape")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(out))):
        raise ValueError("error metrics need finite images (NaN or Inf found)")
    return ref, out
