"""A Mitsuba XML scene read as Mitsuba reads it, through Mitsuba's own parser (`mitsuba.parser`).

`parse_xml` parses a file into Mitsuba's parsed representation and answers what Mitsuba will
read and run, before anything is instantiated:

- `xml_files`: the scene file and every `<include>`d file, as Mitsuba's parser found them;
- `data_files`: each `filename` property (meshes, textures, environment maps, volume grids, after
  `$param` defaults are substituted), resolved by Mitsuba's own file resolver: the scene's folder
  first, then every `<path value=.../>` of the scene, exactly the search Mitsuba does;
- the integrator tree (the scene's own integrator with its nested ones, e.g. `aov` around `path`),
  as Mitsuba property lists, so that `integrator_with_depth` can build the same integrator with
  only `max_depth` / `rr_depth` changed.

Nothing here reads property values from text: depths come from the plugins' property lists.
`remap` replaces a `filename` value before resolution (a scene package maps an absolute path of
an asset folder to its unpacked copy). Parsing changes the file resolver (each `<path>`), so the
resolver is scoped: `with parse_xml(...) as parsed:` restores the caller's resolver on exit,
after `parsed.instantiate()`, which needs it.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

# Mitsuba's documented default when an integrator has no `max_depth`: -1, unbounded (path,
# volpath, volpathmis, ptracer). Python integrators (prb...) carry their own default as an
# attribute, read from the instantiated plugin.
UNBOUNDED = -1
DEFAULT_RR_DEPTH = 5


class XmlSceneError(ValueError):
    """A scene Mitsuba cannot parse, or one of its files cannot be found; Mitsuba's message."""


@dataclass
class IntegratorNode:
    """One integrator of the scene's tree: its property list and its nested integrators."""

    props: object                       # mi.Properties (a copy, owned here)
    children: dict[str, IntegratorNode] = field(default_factory=dict)
    location: str = ""
    foreign: tuple[str, ...] = ()       # nested objects that are not integrators (textures...)

    @property
    def rebuildable(self) -> bool:
        """Whether `integrator_with_depth` can build it from property lists alone."""
        return not self.foreign and all(c.rebuildable for c in self.children.values())

    @property
    def plugin(self) -> str:
        return self.props.plugin_name()

    def leaves(self) -> list[IntegratorNode]:
        """The integrators that trace paths themselves (not wrappers around others)."""
        if not self.children:
            return [self]
        return [leaf for child in self.children.values() for leaf in child.leaves()]

    def describe(self) -> str:
        own = ", ".join(f"{k}={self.props[k]}" for k in self.props.keys()
                        if k not in self.children)
        nested = ", ".join(f"{k}: {c.describe()}" for k, c in self.children.items())
        inner = "; ".join(x for x in (own, nested) if x)
        return f"{self.plugin}({inner})"


@dataclass(frozen=True)
class DataFile:
    """A file a plugin will open: as written (after `$param`), and where Mitsuba finds it."""

    value: str
    resolved: Path
    plugin: str
    location: str


@dataclass
class ParsedXml:
    path: Path
    config: object
    state: object
    xml_files: list[Path]
    data_files: list[DataFile]
    integrator: IntegratorNode | None   # None: the scene names none (Mitsuba uses `path`)

    def instantiate(self):
        import mitsuba.parser as mp

        try:
            return mp.instantiate(self.config, self.state)
        except Exception as error:  # Mitsuba raises RuntimeError with its parser's message
            raise XmlSceneError(mitsuba_message(error)) from None


@contextlib.contextmanager
def parse_xml(path: Path, *, variant: str, remap: dict[str, str] | None = None,
              size: tuple[int | None, int | None] = (None, None),
              params: dict[str, str] | None = None):
    """Parse `path` (see the module docstring); yields a `ParsedXml`. `size` overrides the
    film's width and/or height before anything is built (as a `$resx` parameter would);
    `params` are the scene's `$name` parameters (`frame` of a frame range), as
    `mi.load_file(path, name=value)` takes them."""
    import mitsuba as mi
    import mitsuba.parser as mp

    path = Path(path).resolve()
    before = mi.file_resolver()
    resolver = mi.FileResolver(before)
    resolver.prepend(str(path.parent))     # what mi.load_file does: the scene's folder first
    mi.set_file_resolver(resolver)
    try:
        config = mp.ParserConfig(variant)
        try:
            state = mp.parse_file(config, str(path), **{k: str(v) for k, v in
                                                        (params or {}).items()})
            mp.transform_all(config, state)
        except Exception as error:  # noqa: BLE001 (Mitsuba's parser error, passed on as it is)
            raise XmlSceneError(mitsuba_message(error)) from None
        _set_size(state, size)
        data_files = _data_files(mp, state, mi.file_resolver(), remap or {})
        yield ParsedXml(path=path, config=config, state=state,
                        xml_files=[Path(str(f)).resolve() for f in state.files],
                        data_files=data_files, integrator=integrator_tree_of(state))
    finally:
        mi.set_file_resolver(before)


def mitsuba_message(error: BaseException) -> str:
    """Mitsuba's own message, without its source-file prefix (`[parser.cpp:451] `)."""
    text = str(error).strip() or type(error).__name__
    if text.startswith("[") and "] " in text.split("\n", 1)[0]:
        text = text.split("] ", 1)[1]
    return text


def integrator_with_depth(node: IntegratorNode, max_depth: int, rr_depth: int):
    """The integrator `node` describes with `max_depth` and `rr_depth` set on every path-tracing
    leaf (wrappers such as `aov` or `moment` keep their own settings); (integrator, applied):
    `applied` is False when no leaf takes a depth (e.g. `direct`), in which case Mitsuba would
    have refused the property, so it is not set."""
    import mitsuba as mi

    manager = mi.PluginManager.instance()

    def build(current: IntegratorNode) -> tuple[object, bool]:
        props = mi.Properties(current.props)
        applied = not current.children
        for name, child in current.children.items():
            obj, child_applied = build(child)
            props[name] = obj
            applied = applied and child_applied
        if not current.children:
            trial = mi.Properties(props)
            trial["max_depth"] = int(max_depth)
            trial["rr_depth"] = int(rr_depth)
            obj = manager.create_object(trial)
            if "max_depth" not in trial.unqueried() and "rr_depth" not in trial.unqueried():
                return obj, True
            return manager.create_object(props), False
        return manager.create_object(props), applied

    return build(node)


def depths_of(node: IntegratorNode | None, integrator) -> tuple[int, int]:
    """(max_depth, rr_depth) of the scene's integrator, read from its first leaf's properties;
    an absent one is the plugin's default (Mitsuba's C++ integrators: -1 and 5; Python ones
    carry it as an attribute of the instantiated plugin)."""
    props = node.leaves()[0].props if node is not None else None
    leaf_object = _first_leaf_object(integrator)
    values = []
    for key, default in (("max_depth", UNBOUNDED), ("rr_depth", DEFAULT_RR_DEPTH)):
        if props is not None and key in props.keys():
            values.append(int(props[key]))
        elif isinstance(getattr(leaf_object, key, None), int):
            values.append(int(getattr(leaf_object, key)))
        else:
            values.append(default)
    return values[0], values[1]


def _first_leaf_object(integrator):
    nested = getattr(integrator, "integrators", None)    # not exposed by C++ wrappers
    return nested[0] if nested else integrator


def _set_size(state, size) -> None:
    width, height = size
    if width is None and height is None:
        return
    import mitsuba as mi

    for node in state.nodes:
        if node.type == mi.ObjectType.Film:
            if width is not None:
                node.props["width"] = int(width)
            if height is not None:
                node.props["height"] = int(height)
            for key in ("crop_offset_x", "crop_offset_y", "crop_width", "crop_height"):
                if key in node.props.keys():
                    node.props.remove_property(key)


def _data_files(mp, state, resolver, remap) -> list[DataFile]:
    found = []
    for node in state.nodes:
        props = node.props
        if "filename" not in props.keys() or props.type("filename") != type(props).Type.String:
            continue
        value = props["filename"]
        if value in remap:
            value = remap[value]
            props["filename"] = value
        location = mp.file_location(state, node)
        resolved = Path(str(resolver.resolve(value)))
        if not resolved.is_file():
            raise XmlSceneError(f"At {location}: {props.plugin_name()} reads \"{value}\", which "
                                f"Mitsuba's file resolver does not find (searched: "
                                f"{_search_list(resolver)})")
        found.append(DataFile(value=value, resolved=resolved.resolve(), plugin=props.plugin_name(),
                              location=location))
    return found


def _search_list(resolver) -> str:
    return ", ".join(str(folder) for folder in resolver)


def integrator_tree_of(state) -> IntegratorNode | None:
    """The scene's integrator as a tree of property lists (None: the scene names none)."""
    import mitsuba as mi
    import mitsuba.parser as mp

    nested = set()
    integrators = []
    for index, node in enumerate(state.nodes):
        if node.type == mi.ObjectType.Integrator:
            integrators.append(index)
            for key in node.props.keys():
                if node.props.type(key) == mi.Properties.Type.ResolvedReference:
                    nested.add(node.props[key].index())
    # The scene's integrator is the one no other integrator nests (Mitsuba takes one per scene;
    # the parser may have moved it under a `merge` node, so it is found by type, not position).
    top = [i for i in integrators if i not in nested]
    return _integrator_node(mp, mi, state, top[0]) if top else None


def _integrator_node(mp, mi, state, index: int) -> IntegratorNode:
    node = state.nodes[index]
    own = mi.Properties(node.props)
    children, foreign = {}, []
    for key in node.props.keys():
        if node.props.type(key) == mi.Properties.Type.ResolvedReference:
            child = node.props[key].index()
            if state.nodes[child].type != mi.ObjectType.Integrator:
                foreign.append(key)
                continue
            children[key] = _integrator_node(mp, mi, state, child)
    return IntegratorNode(props=own, children=children, location=mp.file_location(state, node),
                          foreign=tuple(foreign))
