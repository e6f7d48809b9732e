"""Procedural triangle meshes, written as binary PLY files Mitsuba loads in any variant."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np


def bumpy_sphere(*, rings: int, segments: int, bumps: int = 9,
                 amplitude: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """A unit sphere with a sine-bump relief: (vertices Nx3 float32, faces Mx3 int32).

    `2 * rings * segments` faces (poles included as degenerate-free fans), counter-clockwise
    seen from outside, so normals point outwards.
    """
    if rings < 2 or segments < 3:
        raise ValueError(f"a sphere needs rings >= 2 and segments >= 3, got {rings}, {segments}")
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    r = 1.0 + amplitude * np.sin(bumps * t) * np.sin(bumps * p)
    vertices = np.stack([r * np.sin(t) * np.cos(p), r * np.cos(t), r * np.sin(t) * np.sin(p)], axis=-1)
    vertices = vertices.reshape(-1, 3).astype(np.float32)
    i, j = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a = i * segments + j
    b = i * segments + (j + 1) % segments
    c = (i + 1) * segments + j
    d = (i + 1) * segments + (j + 1) % segments
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([b, d, c], -1).reshape(-1, 3)]).astype(np.int32)
    return vertices, faces


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    records = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    records["n"] = 3
    records["idx"] = faces
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with open(tmp, "wb") as out:
        out.write(header.encode("ascii"))
        out.write(np.ascontiguousarray(vertices, dtype="<f4").tobytes())
        out.write(records.tobytes())
    os.replace(tmp, path)


def cached_bumpy_sphere_ply(*, rings: int, segments: int) -> Path:
    """The bumpy sphere as a PLY file in a cache folder (made once per shape)."""
    key = hashlib.sha256(f"bumpy-sphere-v1:{rings}:{segments}".encode()).hexdigest()[:16]
    folder = Path(os.environ.get("MAGARRO_CACHE_DIR") or Path(tempfile.gettempdir()) / "magarro-cache") / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"bumpy-sphere-{key}.ply"
    if not path.exists():
        write_ply(path, *bumpy_sphere(rings=rings, segments=segments))
    return path
