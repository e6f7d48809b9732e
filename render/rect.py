"""Pixel rectangles: a task's area, a tile grown by its band, clipped to the image."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Rect:
    """`w` x `h` pixels whose top-left pixel is (`x`, `y`); x grows right, y down."""

    x: int
    y: int
    w: int
    h: int

    def __post_init__(self) -> None:
        for name in ("x", "y", "w", "h"):
            if not isinstance(getattr(self, name), int) or isinstance(getattr(self, name), bool):
                raise TypeError(f"Rect.{name} must be an int, got {getattr(self, name)!r}")
        if self.w < 1 or self.h < 1 or self.x < 0 or self.y < 0:
            raise ValueError(f"a rectangle needs x, y >= 0 and w, h >= 1, got {self}")

    @property
    def x1(self) -> int:
        return self.x + self.w

    @property
    def y1(self) -> int:
        return self.y + self.h

    @property
    def area(self) -> int:
        return self.w * self.h

    @property
    def slices(self) -> tuple[slice, slice]:
        """numpy index (rows, columns) of this rectangle in an image."""
        return slice(self.y, self.y1), slice(self.x, self.x1)

    def inside(self, width: int, height: int) -> bool:
        return self.x1 <= width and self.y1 <= height

    def grown(self, band: int, width: int, height: int) -> "Rect":
        """This rectangle grown by `band` pixels on every side, clipped to the image."""
        if band < 0:
            raise ValueError(f"band must be >= 0, got {band}")
        x0, y0 = max(0, self.x - band), max(0, self.y - band)
        return Rect(x0, y0, min(width, self.x1 + band) - x0, min(height, self.y1 + band) - y0)

    def touches(self, other: "Rect") -> bool:
        """True when the two rectangles share a border segment of positive length."""
        if self.x1 == other.x or other.x1 == self.x:
            return min(self.y1, other.y1) > max(self.y, other.y)
        if self.y1 == other.y or other.y1 == self.y:
            return min(self.x1, other.x1) > max(self.x, other.x)
        return False

    def union_if_rectangle(self, other: "Rect") -> "Rect | None":
        """The union when it is itself a rectangle (full shared edge), else None."""
        if self.y == other.y and self.h == other.h and (self.x1 == other.x or other.x1 == self.x):
            return Rect(min(self.x, other.x), self.y, self.w + other.w, self.h)
        if self.x == other.x and self.w == other.w and (self.y1 == other.y or other.y1 == self.y):
            return Rect(self.x, min(self.y, other.y), self.w, self.h + other.h)
        return None

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.w, self.h)
