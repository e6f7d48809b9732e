"""magarro.rules: who decides the render settings.

Two rule sets (`--rules`): `samples`, the default, is `sample_allocation` (the Master gives each
task spp_i ~ sqrt(V_i / C_i) samples from the pilot's variance and cost, for the budget that
`--opt`, `--time` or `--target-error` sets; depth and roulette stay the scene's: unbiased); and
`paper`, the render agents' fuzzy expert knowledge (paper, "Using Expert Knowledge"), below.

A rule set is a data file (`pathtracing.rules` is the shipped one; format in `rule_file`),
checked at load (`validation`), evaluated by `engine.FuzzyEngine` on scikit-fuzzy 0.5.0 (one
task) or by the vectorised `mamdani.CompiledRules` (many tasks, the same numbers), and mapped
to a task's max_depth, samples per pixel and band width by `render_settings`. An agent holds one
`expert.Expert` (its own rule file); `fcl` exports a set to IEC 61131-7 FCL; `commands` adds
`magarro rules check | export-fcl | eval`.

Inputs and their universes (what the render core gives per task; finite values outside are
clipped and reported, NaN / inf / None / strings refused):

    C   complexity/size ratio: the task's mean importance, normalised   [0, 1]
    Nd  neighbour difference, normalised                                 [0, 1]
    S   size in pixels (width x height)                                  [1, 4096 * 4096]
    Op  the user's optimisation level, VS=0 S=1 N=2 B=3 VB=4             [0, 4]

Outputs Rl, Ls, Ibs lie in [0, 1]: 0 = cut as far as allowed, 1 = the scene's own setting
(see `render_settings` for the mapping to depth, samples and pixels).
"""
