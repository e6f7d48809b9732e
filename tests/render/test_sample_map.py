"""A task's sample map: blocks over its rectangle, expanded to the pixel kernel's order. Pure."""

import numpy as np
import pytest

from magarro.render.pixel_kernel import pixel_table
from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_map import MAX_BLOCKS, block_size, expand, grid, pooled


def test_expand__blocks_cut_by_the_edge__each_pixel_its_blocks_count_in_table_order():
    rect = Rectangle(3, 2, 5, 3)                     # blocks of 2: 2 rows x 3 columns, edges cut
    counts = np.array([[2, 3, 4], [5, 6, 7]])
    per_pixel = expand(counts, rect, 2)
    table = pixel_table([rect], width=10)
    assert per_pixel.shape == table.shape
    for index, n in zip(table, per_pixel):
        y, x = divmod(int(index), 10)
        assert n == counts[(y - rect.y) // 2, (x - rect.x) // 2]
    assert per_pixel.sum() == 4 * (2 + 3) + 2 * 4 + 2 * (5 + 6) + 7   # blocks' pixels x counts


def test_expand__map_of_another_grid__clear_error():
    with pytest.raises(ValueError, match="needs"):
        expand(np.ones((1, 1)), Rectangle(0, 0, 5, 5), 2)


def test_pooled__means_and_pixels_per_block():
    values = np.arange(30, dtype=float).reshape(5, 6)
    means, pixels = pooled(values, Rectangle(1, 1, 5, 4), 3)
    assert pixels.tolist() == [[9, 6], [3, 2]]
    assert means[0, 0] == pytest.approx(values[1:4, 1:4].mean())
    assert means[1, 1] == pytest.approx(values[4:5, 4:6].mean())


@pytest.mark.parametrize("w, h", [(8, 8), (160, 120), (640, 480), (4096, 2160)])
def test_block_size__any_task__at_most_max_blocks_numbers(w, h):
    rows, cols = grid(Rectangle(0, 0, w, h), block_size(Rectangle(0, 0, w, h)))
    assert rows * cols <= MAX_BLOCKS


def test_sample_map_term__wrong_count_or_grid__refused_on_decode():
    # a map whose counts do not fill its grid, or whose grid does not fit the task's
    # rectangle, is a content error naming it; below 2 samples a block is out of range
    import msgspec

    from magarro.ontology.rendering import RenderTask, SampleMap

    good = SampleMap(block=8, rows=2, columns=1, counts=(4, 8))
    task = dict(work_id="w", task_id="t", scene={"@type": "blob-ref", "url": "http://h/blobs/" + "a" * 64,
                                                  "sha256": "a" * 64, "size": 1},
                image_width=16, image_height=16,
                rect={"@type": "rectangle", "x": 0, "y": 0, "width": 8, "height": 16},
                complexity=0.5, baseline={"@type": "baseline", "spp": 4, "max-depth": 8},
                optimisation="VS", seed=1)
    encoded = msgspec.json.encode({"@type": "render-task", **_kebab(task),
                                   "sample-map": msgspec.to_builtins(good)})
    assert msgspec.json.decode(encoded, type=RenderTask).sample_map == good
    for bad, message in ((dict(rows=3, columns=1, counts=[4, 8, 8]), "does not fit"),
                         (dict(rows=2, columns=1, counts=[4]), "has 1 counts"),
                         (dict(rows=2, columns=1, counts=[1, 8]), ">= 2")):
        term = {"@type": "sample-map", "block": 8, **bad}
        encoded = msgspec.json.encode({"@type": "render-task", **_kebab(task), "sample-map": term})
        with pytest.raises(msgspec.ValidationError, match=message):
            msgspec.json.decode(encoded, type=RenderTask)


def _kebab(fields):
    return {k.replace("_", "-"): v for k, v in fields.items()}
