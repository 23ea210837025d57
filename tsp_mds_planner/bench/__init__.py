"""
The benchmark ``tsp_mds_benchmark``.

Modules: :mod:`.suite` (instances, map locations, the seed paper's Table), :mod:`.peers`
(LKH-3 and OR-Tools on the exact goal matrix), :mod:`.runner` (precompute, modes, reference,
scaling curves, ablation), :mod:`.results` (result dataclasses and their JSON form),
:mod:`.report` (summary, targets, Markdown), :mod:`.plots` and :mod:`.cli` (the command).
"""
