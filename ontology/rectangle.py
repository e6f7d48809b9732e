"""Pixel rectangles: one type from the partition to the composition, on the wire and in the core.

A task's area, a tile grown by its band, the region of a blob of sample sums: all `Rectangle`s.
It is the `rectangle` term of the `magarro-rendering` ontology (registered there) and the render
core's rectangle, so the rectangle an agent receives is the one the core takes, with no
conversion between. Unlike the other terms it takes positional arguments, always in the order
x, y, width, height.
"""

from __future__ import annotations

from typing import Annotated

from msgspec import Meta

from magarro.ontology.language import Term

Pixels = Annotated[int, Meta(ge=0, le=65_536)]
Extent = Annotated[int, Meta(ge=1, le=65_536)]


class Rectangle(Term, tag="rectangle", order=True):
    """Pixels [x, x + width) x [y, y + height) of the image; x grows right, y down."""

    x: Pixels
    y: Pixels
    width: Extent
    height: Extent

    def __post_init__(self) -> None:
        # msgspec checks the ranges above only when decoding: a rectangle built here is checked
        # here (and a ValueError raised here is a validation error on decode).
        for name in ("x", "y", "width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"Rectangle.{name} must be an int, got {value!r}")
        if self.width < 1 or self.height < 1 or self.x < 0 or self.y < 0:
            raise ValueError(f"a rectangle needs x, y >= 0 and width, height >= 1, got {self}")

    @property
    def x1(self) -> int:
        return self.x + self.width

    @property
    def y1(self) -> int:
        return self.y + self.height

    @property
    def size(self) -> int:
        """The paper's Size: the number of pixels."""
        return self.width * self.height

    @property
    def slices(self) -> tuple[slice, slice]:
        """numpy index (rows, columns) of this rectangle in an image."""
        return slice(self.y, self.y1), slice(self.x, self.x1)

    def fits(self, width: int, height: int) -> bool:
        """Inside a `width` x `height` image."""
        return self.x1 <= width and self.y1 <= height

    def holds(self, other: Rectangle) -> bool:
        """`other` lies inside this rectangle."""
        return (self.x <= other.x and self.y <= other.y
                and other.x1 <= self.x1 and other.y1 <= self.y1)

    def grown(self, band: int, width: int, height: int) -> Rectangle:
        """This rectangle grown by `band` pixels on every side, clipped to the image."""
        if band < 0:
            raise ValueError(f"band must be >= 0, got {band}")
        x0, y0 = max(0, self.x - band), max(0, self.y - band)
        return Rectangle(x0, y0, min(width, self.x1 + band) - x0, min(height, self.y1 + band) - y0)

    def touches(self, other: Rectangle) -> bool:
        """True when the two rectangles share a border segment of positive length."""
        if self.x1 == other.x or other.x1 == self.x:
            return min(self.y1, other.y1) > max(self.y, other.y)
        if self.y1 == other.y or other.y1 == self.y:
            return min(self.x1, other.x1) > max(self.x, other.x)
        return False

    def union_if_rectangle(self, other: Rectangle) -> Rectangle | None:
        """The union when it is itself a rectangle (full shared edge), else None."""
        if self.y == other.y and self.height == other.height and (
                self.x1 == other.x or other.x1 == self.x):
            return Rectangle(min(self.x, other.x), self.y, self.width + other.width, self.height)
        if self.x == other.x and self.width == other.width and (
                self.y1 == other.y or other.y1 == self.y):
            return Rectangle(self.x, min(self.y, other.y), self.width, self.height + other.height)
        return None

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.width, self.height)

    def describe(self) -> str:
        return f"{self.x},{self.y} {self.width}x{self.height}"
