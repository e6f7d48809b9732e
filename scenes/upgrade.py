"""`magarro upgrade OLD.xml -o NEW.xml`: a Mitsuba 0.x scene rewritten for Mitsuba 3.

Mitsuba 3 reads a file whose `version` is below 2.0 only partly: it renames camelCase properties
itself, but refuses `<lookAt>` and ships no upgrade tool. The rewrite here is the table below,
applied to the XML tree (comments and layout kept):

| 0.x                                  | Mitsuba 3                         |
|--------------------------------------|-----------------------------------|
| `<lookAt .../>`                      | `<lookat .../>`                   |
| `name="toWorld"`, `maxDepth`, `intIOR` | `to_world`, `max_depth`, `int_ior` (every `name`) |
| `<scene version="0.5.0">`            | `<scene version="3.0.0">`         |

Whatever else Mitsuba 3 refuses (a removed plugin such as `phong`, a removed property) cannot
be translated mechanically: the upgraded file is test-loaded by Mitsuba and its own message,
which names the element's line in NEW.xml (or the included file it is in: upgrade included 0.x
files the same way), is returned for the user to change by hand.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

TARGET_VERSION = "3.0.0"
TAG_RENAMES = {"lookAt": "lookat"}
_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])")


class UpgradeError(ValueError):
    """The file is not a Mitsuba scene, or Mitsuba 3 refuses what the rewrite produced."""


@dataclass
class Upgrade:
    """What the rewrite changed (one line each) and what is left to change by hand."""

    changes: list[str] = field(default_factory=list)
    problem: str | None = None      # Mitsuba 3's message when it refuses the upgraded file


def snake_case(name: str) -> str:
    """`toWorld` -> `to_world`, `intIOR` -> `int_ior`; names already in snake case unchanged."""
    return _CAMEL.sub("_", name).lower() if any(c.isupper() for c in name) else name


def upgrade_text(text: str, *, source: str = "scene") -> tuple[str, list[str]]:
    """The upgraded XML text and the list of changes (pure: no Mitsuba)."""
    try:
        root = ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    except ET.ParseError as error:
        raise UpgradeError(f"{source}: not an XML file: {error}") from None
    if root.tag != "scene":
        raise UpgradeError(f"{source}: the root element is <{root.tag}>, not <scene>")
    changes: list[str] = []
    version = root.get("version", "")
    if version != TARGET_VERSION:
        changes.append(f"scene version {version or '(none)'} -> {TARGET_VERSION}")
        root.set("version", TARGET_VERSION)
    renamed_tags: dict[str, int] = {}
    renamed_names: dict[tuple[str, str], int] = {}
    for element in root.iter():
        if not isinstance(element.tag, str):     # a comment
            continue
        if element.tag in TAG_RENAMES:
            new = TAG_RENAMES[element.tag]
            renamed_tags[f"<{element.tag}> -> <{new}>"] = renamed_tags.get(f"<{element.tag}> -> <{new}>", 0) + 1
            element.tag = new
        name = element.get("name")
        if name and snake_case(name) != name:
            key = (name, snake_case(name))
            renamed_names[key] = renamed_names.get(key, 0) + 1
            element.set("name", snake_case(name))
    changes += [f"{what} ({n}x)" for what, n in renamed_tags.items()]
    changes += [f"property {old} -> {new} ({n}x)" for (old, new), n in renamed_names.items()]
    body = ET.tostring(root, encoding="unicode")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + body + "\n", changes


def upgrade_file(old: Path, new: Path, *, variant: str | None = None) -> Upgrade:
    """Writes the upgraded `old` to `new` and test-loads it with Mitsuba 3."""
    old, new = Path(old), Path(new)
    try:
        text = old.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise UpgradeError(f"{old}: cannot read it: {error}") from None
    upgraded, changes = upgrade_text(text, source=str(old))
    if old.resolve() == new.resolve():
        raise UpgradeError(f"{new}: the output would overwrite the input; name another file")
    new.parent.mkdir(parents=True, exist_ok=True)
    new.write_text(upgraded, encoding="utf-8")
    result = Upgrade(changes=changes)
    if new.resolve().parent != old.resolve().parent and ("filename" in text):
        result.changes.append(f"note: relative file names still point into {old.parent}; "
                              "keep NEW.xml beside OLD.xml or copy the files")
    result.problem = _mitsuba_problem(new, variant)
    return result


def _mitsuba_problem(path: Path, variant: str | None) -> str | None:
    from magarro.render.scene import SceneError, load_scene

    try:
        load_scene(path, variant=variant)
    except SceneError as error:
        return str(error)
    return None
