"""magarro.render: the pixel side, pure functions over numpy and Mitsuba, no agent in them.

Modules (import them directly; nothing is imported here, so `import magarro.render` stays cheap):

- variant: `select_variant(requested=None)`: llvm_ad_rgb, scalar_rgb fallback, MAGARRO_VARIANT.
- scene: `load_scene(name_or_xml, width=, height=, baseline=, variant=, options=, remap=,
  confine_to=)` -> `LoadedScene` (digest, variant, width, height, baseline, lock-serialised
  `render(rect, ...)`, `integrator(max_depth, rr_depth)`: the scene's own integrator or the same
  with only those two changed); scene_xml: XML scenes through Mitsuba's own parser (files it
  reads, integrator tree); cache: the one cache folder and its cleaning policy.
- importance: `importance_map(scene)` -> `ImportanceMap` (cost per pixel, background and
  specular masks, `predicted_seconds(rect, spp=)`, `grey()`); `map_from_cost` for synthetic maps.
- partition: `partition(imap, level=1|2|3, tasks=, min_size=)` -> `Partition` of the
  ontology's `TaskOutline`s (rect, cost in seconds, complexity as a ratio in [0, 1),
  neighbour_difference, background_only, specular_fraction, uniform) and `left_out` notes.
- pixel_kernel: `render_sums(scene, rects, spp=, seed=, max_depth=, rr_depth=)` -> `SampleSums`
  (also `LoadedScene.render_sums`): two compiled kernels per (scene, max_depth, rr_depth)
  (uniform, sample map; `build_kernels`), pixels as data, the scene's own integrator;
  `count_kernels` (drjit's kernel history).
- sample_sums: `SampleSums`, `SumsAccumulator` (exact sums that add), `resolve`, `halves`,
  `pixel_error` / `estimated_relmse` (from the even and odd halves), `.npy` codec.
- pilot: `pilot_pass(scene, work_id, tasks, spp=, ...)` -> `Pilot` (times less the fixed pass cost,
  the pilot's sums, kernels built).
- rect: `Rectangle(x, y, width, height)`, the one rectangle of the core and of the ontology.
- tile: `render_tile(scene, rect, spp=, max_depth=, band=, seed=, rr_depth=, task_id=)` ->
  `RenderedTile` (its `tile-spec`, the one record of a tile's settings, pixels float32 linear
  over `spec.tile`, seconds, `record()`), `task_seed`, `pixels_to_npy` / `pixels_from_npy`.
- interpolation_band: `compose([(tile, pixels)], width, height)`, a tile being anything with a
  `task_id` and a `spec` (`Banded`) -> `Composition` (image, rejected tiles,
  uncovered pixels).
- metrics: `relmse`, `rmse`, `flip`, `error_report`. reference: `reference_image` (cached).
- image_io: `write_exr` / `read_exr` (drjit threads raised), `write_png` (sRGB).
- local: `render_local(scene, LocalOptions(...), reference=)`; commands: `magarro render --local`.
"""
