"""One concept, one class, one name: each merged concept has one home, used on the wire and in the
render core alike, and no class name is defined twice in the package.

The scan reads the source (ast), so a twin that comes back in any module fails here, even one that
no test imports.
"""

from __future__ import annotations

import ast
import functools
import inspect
import typing
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "ontology", "platform", "render", "rules", "scenes")

# Names defined twice on purpose: FIPA's `done` predicate, one term in each ontology that answers
# an action (agent management, the farm's queue); and the ontology's private base of terms.
SAME_NAME_ON_PURPOSE = {"Done", "_Value"}


@functools.cache
def _classes() -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in tree.body:
                if isinstance(node, ast.ClassDef):
                    found.setdefault(node.name, []).append(str(path.relative_to(ROOT)))
    return found


def test_no_class_name__defined_in_two_modules():
    twins = {name: where for name, where in _classes().items()
             if len(where) > 1 and name not in SAME_NAME_ON_PURPOSE}
    assert twins == {}


@pytest.mark.parametrize("name, home", [
    ("Rectangle", "ontology/rectangle.py"),
    ("Baseline", "ontology/baseline.py"),
    ("OpenTask", "ontology/rendering.py"),
    ("Bid", "ontology/rendering.py"),
    ("TileResult", "ontology/rendering.py"),
    ("TileSpec", "ontology/rendering.py"),
    ("RenderedTile", "render/tile.py"),
    ("TaskOutline", "ontology/rendering.py"),
    ("Proposal", "platform/interaction.py"),
    ("Outcome", "platform/interaction.py"),
    ("TaskEnd", "agents/credits.py"),
    ("Violation", "platform/trace_check.py"),
])
def test_merged_concept__one_home(name, home):
    assert _classes()[name] == [home]


@pytest.mark.parametrize("copy", ["Rect", "TileSettings", "Task"])
def test_copies_merged_away__not_back(copy):
    # Rect was the render core's rectangle, TileSettings a tile-spec without its identity,
    # partition.Task a task-outline the Analyst converted field by field
    assert copy not in _classes()


def test_wire_terms__are_the_render_core_classes():
    from magarro.ontology.rendering import RENDERING
    from magarro.ontology.rectangle import Rectangle
    from magarro.ontology.baseline import Baseline

    assert RENDERING.tags["rectangle"] is Rectangle
    assert RENDERING.tags["baseline"] is Baseline


def test_terms__decoded_from_the_wire__are_what_the_core_and_the_rules_take():
    # a render-task as an agent decodes it: its rectangle feeds the core, its baseline the rules
    from magarro.ontology.rendering import RENDERING, BlobRef, Level, RenderTask
    from magarro.ontology.rectangle import Rectangle
    from magarro.rules.expert import Expert, TaskSituation
    from magarro.ontology.baseline import Baseline

    sha = "a" * 64
    task = RenderTask(work_id="w", task_id="t", image_width=64, image_height=32,
                      scene=BlobRef(url=f"http://127.0.0.1:1/blobs/{sha}", sha256=sha, size=1),
                      rect=Rectangle(8, 4, 16, 8), complexity=0.5,
                      baseline=Baseline(spp=64, max_depth=-1), optimisation=Level.VB, seed=1)
    decoded = RENDERING.decode(RENDERING.encode(task))
    assert type(decoded.rect) is Rectangle and type(decoded.baseline) is Baseline
    assert decoded.rect.grown(2, 64, 32) == Rectangle(6, 2, 20, 12)
    settings = Expert.from_file().choose(TaskSituation(
        complexity=decoded.complexity, neighbour_difference=0.0, size_px=decoded.rect.size,
        optimisation="VB"), decoded.baseline)
    assert settings.max_depth == -1 or 1 <= settings.max_depth < 16


def test_auction__resolves_the_terms_an_agent_sends():
    from magarro.agents.auction import resolve
    from magarro.agents.credits import CreditLedger
    from magarro.ontology.rendering import RENDERING, Bid, BidChoice, CallForBids, OpenTask

    cfp = RENDERING.decode(RENDERING.encode(CallForBids(work_id="w", tasks=(
        OpenTask(task_id="t1", complexity=0.9), OpenTask(task_id="t2", complexity=0.2)))))
    bid = RENDERING.decode(RENDERING.encode(Bid(work_id="w", choices=(
        BidChoice(task_id="t1", t_est=2.0),))))
    result = resolve(cfp.tasks, {"a@x": bid}, CreditLedger())
    assert result.winner_of("t1") == "a@x" and result.unassigned == ("t2",)


def test_compose__takes_an_agents_tile_result_as_it_is():
    # the Master's sums resolved over spec.tile next to the tile-result term itself: no rebuilt
    # render-core tile between them
    from magarro.ontology.rendering import BlobRef, TileResult, TileSpec
    from magarro.render.interpolation_band import compose
    from magarro.ontology.rectangle import Rectangle

    sha = "b" * 64
    ref = BlobRef(url=f"http://127.0.0.1:1/blobs/{sha}", sha256=sha, size=1)
    tiles = []
    for i, rect in enumerate((Rectangle(0, 0, 4, 4), Rectangle(4, 0, 4, 4))):
        spec = TileSpec(scene_sha256=sha, image_width=8, image_height=4, rect=rect, band=1,
                        spp=4, max_depth=4, seed=i, variant="llvm_ad_rgb")
        tile = TileResult(work_id="w", task_id=f"t{i}", spec=spec, tile=ref, t_real=1.0)
        tiles.append((tile, np.full((spec.tile.height, spec.tile.width, 3), float(i),
                                    dtype=np.float32)))
    composed = compose(tiles, 8, 4)
    assert composed.complete
    assert composed.image[0, 0, 0] == 0.0 and composed.image[0, 7, 0] == 1.0
    assert 0.0 < composed.image[0, 4, 0] < 1.0     # blended across the band


def test_cost_is_seconds__complexity_a_ratio():
    from magarro.ontology.rendering import TaskOutline
    from magarro.render.importance import map_from_cost
    from magarro.render.partition import partition

    fields = set(inspect.signature(TaskOutline).parameters)
    assert {"cost", "complexity"} <= fields and not fields & {"relative_complexity", "w", "h"}
    cost = np.ones((16, 32))
    cost[:, 16:] = 3.0
    parts = partition(map_from_cost(cost), level=1, max_cost=800, min_size=4)   # two halves
    assert all(type(t) is TaskOutline for t in parts.tasks)   # the Analyst sends them as they are
    cheap, dear = sorted(parts.tasks, key=lambda t: t.cost)
    assert cheap.cost == pytest.approx(16 * 16) and dear.cost == pytest.approx(3 * 16 * 16)
    assert cheap.complexity == pytest.approx(0.5 / 1.5) and dear.complexity == pytest.approx(0.6)
    hints = typing.get_type_hints(TaskOutline, include_extras=True)
    assert typing.get_args(hints["complexity"])[1].le == 1   # a ratio squashed to [0, 1]
