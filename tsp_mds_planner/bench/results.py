"""
Results of ``tsp_mds_benchmark`` as dataclasses, and their JSON form.

Every class has ``to_dict`` (the JSON object written to ``results.json``) and ``from_dict``
(its inverse, used by ``--render``). Live objects (planners, tours) are never stored here: the
runner keeps the seed-0 tours it needs for the figures apart from the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

__all__ = [
    'PLAN_STAGES', 'PRECOMPUTE_STAGES', 'READINESS_SECTIONS', 'AblationResult', 'AblationRow',
    'CtuPrecompute', 'GoalScaling', 'GoalScalingRow', 'InitAblationResult', 'InitAblationRow',
    'InstanceResult', 'LargeNResult', 'ModeResult', 'PeerResult', 'PlanRun', 'ProcessPlan',
    'PrecomputeScaling', 'PrecomputeScalingRow', 'Reference', 'Report', 'Scaling', 'Summary',
    'StartCurve', 'TimedTour', 'percent_above',
]

#: Keys of ``results.json`` written by ``--real-maps`` / ``--scaling`` (fresh processes).
READINESS_SECTIONS = ('real_maps', 'precompute_memory', 'readiness_targets')
#: Timed stages of a precompute (``TourPlanner.timings``) and of a request (``Tour.timings``).
PRECOMPUTE_STAGES = ('visibility_graph', 'shortest_paths', 'CDT', 'vertex_distances', 'MDS')
PLAN_STAGES = ('lifting', 'som', 'goal_distances', 'refinement', 'evaluation')
#: Refinement modes the benchmark compares on every instance (``auto`` runs ``geodesic`` at
#: these sizes; ``sparse`` is for goal sets beyond them).
COMPARED_MODES = ('none', 'embedding', 'geodesic')


def percent_above(length: float, ref: float) -> float:
    """``100 (length / ref - 1)``: how many percent ``length`` is above the reference."""
    return 100.0 * (length / ref - 1.0)


def _floats(data: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in data.items()}


@dataclass
class PlanRun:
    """One planner request: a refinement mode with one SOM seed."""

    seed: int
    length: float
    seconds: float
    timings: dict[str, float]
    som_epochs: int

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this run."""
        return {'seed': self.seed, 'length': self.length, 'seconds': self.seconds,
                'timings': dict(self.timings), 'som_epochs': self.som_epochs}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlanRun:
        """Inverse of :meth:`to_dict`."""
        return cls(seed=int(data['seed']), length=float(data['length']),
                   seconds=float(data['seconds']), timings=_floats(data['timings']),
                   som_epochs=int(data['som_epochs']))


@dataclass
class ModeResult:
    """
    All seeds of one refinement mode on one instance, with their statistics.

    ``pdm`` / ``pdb``: percent above the reference of the mean / best length; times are means
    over the seeds.
    """

    runs: list[PlanRun]
    order_seed0: list[int]
    pdm: float = math.nan
    pdb: float = math.nan
    mean_length: float = math.nan
    plan_seconds: float = math.nan
    stage_seconds: dict[str, float] = field(default_factory=dict)

    def score(self, ref: float, stages: tuple[str, ...]) -> None:
        """Fill the statistics against the reference length ``ref``."""
        lengths = [r.length for r in self.runs]
        self.pdm = percent_above(float(np.mean(lengths)), ref)
        self.pdb = percent_above(float(np.min(lengths)), ref)
        self.mean_length = float(np.mean(lengths))
        self.plan_seconds = float(np.mean([r.seconds for r in self.runs]))
        self.stage_seconds = {s: float(np.mean([r.timings.get(s, 0.0) for r in self.runs]))
                              for s in stages}

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this mode."""
        return {'runs': [r.to_dict() for r in self.runs], 'order_seed0': list(self.order_seed0),
                'pdm': self.pdm, 'pdb': self.pdb, 'mean_length': self.mean_length,
                'plan_seconds': self.plan_seconds, 'stage_seconds': dict(self.stage_seconds)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModeResult:
        """Inverse of :meth:`to_dict`."""
        return cls(runs=[PlanRun.from_dict(r) for r in data['runs']],
                   order_seed0=[int(i) for i in data['order_seed0']], pdm=float(data['pdm']),
                   pdb=float(data['pdb']), mean_length=float(data['mean_length']),
                   plan_seconds=float(data['plan_seconds']),
                   stage_seconds=_floats(data['stage_seconds']))


@dataclass
class PeerResult:
    """
    One peer solver's tour, timed as a request (goal matrix, ordering, path).

    ``runs`` is set for LKH-3, ``time_limit`` for OR-Tools; ``pd`` is the percent above the
    reference.
    """

    length: float
    seconds: float
    matrix_seconds: float
    solve_seconds: float
    order: list[int]
    runs: int | None = None
    time_limit: float | None = None
    pd: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this peer (``runs`` / ``time_limit`` only when set)."""
        out: dict[str, Any] = {'length': self.length, 'seconds': self.seconds,
                               'matrix_seconds': self.matrix_seconds,
                               'solve_seconds': self.solve_seconds, 'order': list(self.order)}
        if self.runs is not None:
            out['runs'] = self.runs
        if self.time_limit is not None:
            out['time_limit'] = self.time_limit
        out['pd'] = self.pd
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PeerResult:
        """Inverse of :meth:`to_dict`."""
        return cls(length=float(data['length']), seconds=float(data['seconds']),
                   matrix_seconds=float(data['matrix_seconds']),
                   solve_seconds=float(data['solve_seconds']),
                   order=[int(i) for i in data['order']], runs=data.get('runs'),
                   time_limit=data.get('time_limit'), pd=float(data['pd']))


@dataclass
class Reference:
    """
    The reference length L_ref of an instance.

    The best of LKH-3 with ``lkh_runs`` runs and every tour seen in the run; ``source`` says
    which (``'lkh'`` or ``'best seen'``). ``paper_L_opt`` / ``matches_paper`` are set on the
    instances with the seed paper's own goals.
    """

    lkh_runs: int
    lkh_length: float
    length: float
    seconds: float
    source: str
    paper_L_opt: float | None = None
    matches_paper: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON object of the reference (key ``from`` for :attr:`source`)."""
        out: dict[str, Any] = {'lkh_runs': self.lkh_runs, 'lkh_length': self.lkh_length,
                               'length': self.length, 'seconds': self.seconds,
                               'from': self.source}
        if self.paper_L_opt is not None:
            out['paper_L_opt'] = self.paper_L_opt
            out['matches_paper'] = self.matches_paper
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Reference:
        """Inverse of :meth:`to_dict`."""
        return cls(lkh_runs=int(data['lkh_runs']), lkh_length=float(data['lkh_length']),
                   length=float(data['length']), seconds=float(data['seconds']),
                   source=data['from'], paper_L_opt=data.get('paper_L_opt'),
                   matches_paper=data.get('matches_paper'))


@dataclass
class InstanceResult:
    """Everything measured on one instance: map figures, precompute, modes, peers, reference."""

    name: str
    map: str  # noqa: A003 (the results.json key)
    n: int
    goal_source: str
    paper_row: str | None
    map_vertices: int
    reflex_vertices: int
    cdt_vertices: int
    precompute: dict[str, float]
    precompute_seconds: float
    stress: float
    modes: dict[str, ModeResult]
    peers: dict[str, PeerResult]
    reference: Reference
    load_average: list[float | None]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this instance."""
        return {'name': self.name, 'map': self.map, 'n': self.n, 'goal_source': self.goal_source,
                'paper_row': self.paper_row, 'map_vertices': self.map_vertices,
                'reflex_vertices': self.reflex_vertices, 'cdt_vertices': self.cdt_vertices,
                'precompute': dict(self.precompute),
                'precompute_seconds': self.precompute_seconds, 'stress': self.stress,
                'modes': {k: v.to_dict() for k, v in self.modes.items()},
                'peers': {k: v.to_dict() for k, v in self.peers.items()},
                'reference': self.reference.to_dict(), 'load_average': list(self.load_average)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InstanceResult:
        """Inverse of :meth:`to_dict`."""
        return cls(name=data['name'], map=data['map'], n=int(data['n']),
                   goal_source=data['goal_source'], paper_row=data['paper_row'],
                   map_vertices=int(data['map_vertices']),
                   reflex_vertices=int(data['reflex_vertices']),
                   cdt_vertices=int(data['cdt_vertices']),
                   precompute=_floats(data['precompute']),
                   precompute_seconds=float(data['precompute_seconds']),
                   stress=float(data['stress']),
                   modes={k: ModeResult.from_dict(v) for k, v in data['modes'].items()},
                   peers={k: PeerResult.from_dict(v) for k, v in data['peers'].items()},
                   reference=Reference.from_dict(data['reference']),
                   load_average=list(data.get('load_average', [])))


@dataclass
class PrecomputeScalingRow:
    """Precompute of ``dense_grid(k)``: its vertices, stage timings and total seconds."""

    k: int
    vertices: int
    timings: dict[str, float]
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this row."""
        return {'k': self.k, 'vertices': self.vertices, 'timings': dict(self.timings),
                'seconds': self.seconds}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PrecomputeScalingRow:
        """Inverse of :meth:`to_dict`."""
        return cls(k=int(data['k']), vertices=int(data['vertices']),
                   timings=_floats(data['timings']), seconds=float(data['seconds']))


@dataclass
class PrecomputeScaling:
    """Precompute time against map vertices, with fitted log-log exponents (None: too few)."""

    rows: list[PrecomputeScalingRow]
    exponent: float | None
    stage_exponents: dict[str, float | None]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this curve."""
        return {'rows': [r.to_dict() for r in self.rows], 'exponent': self.exponent,
                'stage_exponents': dict(self.stage_exponents)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PrecomputeScaling:
        """Inverse of :meth:`to_dict`."""
        return cls(rows=[PrecomputeScalingRow.from_dict(r) for r in data['rows']],
                   exponent=data['exponent'], stage_exponents=dict(data['stage_exponents']))


@dataclass
class TimedTour:
    """
    Time and length of one request on the goal-scaling curve (timings: planner stages).

    The ``--large-n`` curve, measured in fresh processes, also sets the refinement that ran
    (``refine``) and the process's resident-set peaks after the precompute and after the plan
    (MiB).
    """

    seconds: float
    length: float
    timings: dict[str, float] | None = None
    refine: str | None = None
    precompute_rss_mb: float | None = None
    peak_rss_mb: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON object (the optional fields only when set)."""
        out: dict[str, Any] = {'seconds': self.seconds, 'length': self.length}
        if self.timings is not None:
            out['timings'] = dict(self.timings)
        for key in ('refine', 'precompute_rss_mb', 'peak_rss_mb'):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TimedTour:
        """Inverse of :meth:`to_dict`."""
        timings = data.get('timings')
        return cls(seconds=float(data['seconds']), length=float(data['length']),
                   timings=_floats(timings) if timings is not None else None,
                   refine=data.get('refine'), precompute_rss_mb=data.get('precompute_rss_mb'),
                   peak_rss_mb=data.get('peak_rss_mb'))


@dataclass
class GoalScalingRow:
    """One goal count of the goal-scaling curve: a :class:`TimedTour` per mode and peer."""

    n: int
    solvers: dict[str, TimedTour]

    def to_dict(self) -> dict[str, Any]:
        """JSON object: ``n`` and one key per solver."""
        return {'n': self.n, **{k: v.to_dict() for k, v in self.solvers.items()}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GoalScalingRow:
        """Inverse of :meth:`to_dict`."""
        return cls(n=int(data['n']), solvers={k: TimedTour.from_dict(v)
                                              for k, v in data.items() if k != 'n'})


@dataclass
class GoalScaling:
    """
    Plan time against the number of goals on one map, with fitted exponents per solver.

    ``memory_exponents``: the same fit of the peak RSS above the process baseline, where the
    curve has memory figures (``--large-n``).
    """

    map: str  # noqa: A003 (the results.json key)
    rows: list[GoalScalingRow]
    exponents: dict[str, float | None]
    memory_exponents: dict[str, float | None] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this curve (``memory_exponents`` only when set)."""
        out: dict[str, Any] = {'map': self.map, 'rows': [r.to_dict() for r in self.rows],
                               'exponents': dict(self.exponents)}
        if self.memory_exponents:
            out['memory_exponents'] = dict(self.memory_exponents)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GoalScaling:
        """Inverse of :meth:`to_dict`."""
        return cls(map=data['map'], rows=[GoalScalingRow.from_dict(r) for r in data['rows']],
                   exponents=dict(data['exponents']),
                   memory_exponents=dict(data.get('memory_exponents', {})))


@dataclass
class CtuPrecompute:
    """Precompute time of a CTU map of the suite (the red marks of the scaling plot)."""

    name: str
    vertices: int
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this point."""
        return {'name': self.name, 'vertices': self.vertices, 'seconds': self.seconds}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CtuPrecompute:
        """Inverse of :meth:`to_dict`."""
        return cls(name=data['name'], vertices=int(data['vertices']),
                   seconds=float(data['seconds']))


@dataclass
class Scaling:
    """Both scaling curves (either may be missing) and the CTU maps' precompute times."""

    precompute: PrecomputeScaling | None = None
    ctu_maps: list[CtuPrecompute] = field(default_factory=list)
    goals: GoalScaling | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON object (missing curves left out)."""
        out: dict[str, Any] = {}
        if self.precompute is not None:
            out['precompute'] = self.precompute.to_dict()
        out['ctu_maps'] = [c.to_dict() for c in self.ctu_maps]
        if self.goals is not None:
            out['goals'] = self.goals.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scaling:
        """Inverse of :meth:`to_dict`."""
        pre, goals = data.get('precompute'), data.get('goals')
        return cls(precompute=PrecomputeScaling.from_dict(pre) if pre else None,
                   ctu_maps=[CtuPrecompute.from_dict(c) for c in data.get('ctu_maps', [])],
                   goals=GoalScaling.from_dict(goals) if goals else None)


@dataclass
class Summary:
    """Suite means per solver and the targets (name -> plain JSON data with a ``met`` flag)."""

    mean_pdm: dict[str, float]
    mean_pdb: dict[str, float]
    targets: dict[str, dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of the summary."""
        return {'mean_pdm': dict(self.mean_pdm), 'mean_pdb': dict(self.mean_pdb),
                'targets': self.targets}


@dataclass
class Report:
    """A whole benchmark run: settings, machine, instances, scaling, summary, figure files."""

    command: str
    machine: dict[str, Any]
    options: dict[str, Any]
    instances: list[InstanceResult]
    summary: Summary
    scaling: Scaling | None = None
    figures: list[str] = field(default_factory=list)
    total_seconds: float = math.nan
    #: Fresh-process sections (plain JSON data of :mod:`tsp_mds_planner.bench.readiness`),
    #: keyed as in :data:`READINESS_SECTIONS`; a missing key was not measured.
    readiness: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``results.json``."""
        out: dict[str, Any] = {'command': self.command, 'machine': dict(self.machine),
                               'options': dict(self.options)}
        if self.scaling is not None:
            out['scaling'] = self.scaling.to_dict()
        out.update({k: self.readiness[k] for k in READINESS_SECTIONS if k in self.readiness})
        out.update({'summary': self.summary.to_dict(), 'figures': list(self.figures),
                    'total_seconds': self.total_seconds,
                    'instances': [r.to_dict() for r in self.instances]})
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], summary: Summary) -> Report:
        """Report of a ``results.json`` object, with a (re-computed) ``summary``."""
        scaling = data.get('scaling')
        return cls(command=data['command'], machine=dict(data['machine']),
                   options=dict(data['options']),
                   instances=[InstanceResult.from_dict(r) for r in data['instances']],
                   summary=summary, scaling=Scaling.from_dict(scaling) if scaling else None,
                   figures=list(data.get('figures', [])),
                   total_seconds=float(data.get('total_seconds', math.nan)),
                   readiness={k: data[k] for k in READINESS_SECTIONS if k in data})


@dataclass
class AblationRow:
    """One instance of the ablation: reference length and, per variant, PDMs and precompute."""

    name: str
    n: int
    ref: float
    variants: dict[str, dict[str, float]]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this row."""
        return {'name': self.name, 'n': self.n, 'ref': self.ref,
                'variants': {k: dict(v) for k, v in self.variants.items()}}


@dataclass
class AblationResult:
    """The embedding-option ablation: rows per instance and means per variant."""

    seeds: int
    rows: list[AblationRow]
    means: dict[str, dict[str, float]]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``ablation.json``."""
        return {'seeds': self.seeds, 'rows': [r.to_dict() for r in self.rows],
                'means': {k: dict(v) for k, v in self.means.items()}}


@dataclass
class StartCurve:
    """
    One initial tour of ``--ablation-init`` on one instance: its refinement curve per seed.

    ``lengths[s][b]`` is seed ``s``'s tour length after kick budget ``b`` (budget 0: the plain
    local search), ``seconds[s][b]`` the wall time to get there, the start's construction
    included (the goal matrix and the neighbour lists, common to every start, are not).
    """

    start_lengths: list[float]
    construction_seconds: list[float]
    lengths: list[list[float]]
    seconds: list[list[float]]
    #: Statistics against the instance's reference (:meth:`score`): mean over the seeds.
    start_pdm: float = math.nan
    pdm: list[float] = field(default_factory=list)
    mean_seconds: list[float] = field(default_factory=list)

    def score(self, ref: float) -> None:
        """Fill the mean PDMs and times against the reference length ``ref``."""
        self.start_pdm = percent_above(float(np.mean(self.start_lengths)), ref)
        self.pdm = [percent_above(float(v), ref) for v in np.mean(self.lengths, axis=0)]
        self.mean_seconds = [float(v) for v in np.mean(self.seconds, axis=0)]

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this curve."""
        return {'start_pdm': self.start_pdm, 'pdm': list(self.pdm),
                'seconds': list(self.mean_seconds),
                'runs': {'start_lengths': list(self.start_lengths),
                         'construction_seconds': list(self.construction_seconds),
                         'lengths': [list(r) for r in self.lengths],
                         'seconds': [list(r) for r in self.seconds]}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StartCurve:
        """Inverse of :meth:`to_dict`."""
        runs = data['runs']
        return cls(start_lengths=[float(v) for v in runs['start_lengths']],
                   construction_seconds=[float(v) for v in runs['construction_seconds']],
                   lengths=[[float(v) for v in r] for r in runs['lengths']],
                   seconds=[[float(v) for v in r] for r in runs['seconds']],
                   start_pdm=float(data['start_pdm']), pdm=[float(v) for v in data['pdm']],
                   mean_seconds=[float(v) for v in data['seconds']])


@dataclass
class InitAblationRow:
    """One map and goal count of ``--ablation-init``: every start's curve, one reference."""

    map: str  # noqa: A003 (the results.json key)
    map_file: str
    n: int
    goal_source: str
    seeds: int
    kicks: list[int]
    matrix_seconds: float
    neighbours_seconds: float
    starts: dict[str, StartCurve]
    reference: float = math.nan
    reference_source: str = ''
    lkh_length: float | None = None
    lkh_seconds: float | None = None

    def score(self, lkh: tuple[float, float] | None = None) -> None:
        """
        Set the reference and score every curve against it.

        The reference is the best tour of the row, or LKH-3's ``(length, seconds)`` if shorter.
        """
        seen = min(min(min(r) for r in c.lengths) for c in self.starts.values())
        self.reference, self.reference_source = seen, 'best seen'
        if lkh is not None:
            self.lkh_length, self.lkh_seconds = lkh
            if lkh[0] < seen:
                self.reference, self.reference_source = lkh[0], 'lkh'
        for curve in self.starts.values():
            curve.score(self.reference)

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this row."""
        return {'map': self.map, 'map_file': self.map_file, 'n': self.n,
                'goal_source': self.goal_source, 'seeds': self.seeds, 'kicks': list(self.kicks),
                'matrix_seconds': self.matrix_seconds,
                'neighbours_seconds': self.neighbours_seconds, 'reference': self.reference,
                'reference_source': self.reference_source, 'lkh_length': self.lkh_length,
                'lkh_seconds': self.lkh_seconds,
                'starts': {k: v.to_dict() for k, v in self.starts.items()}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InitAblationRow:
        """Inverse of :meth:`to_dict`."""
        return cls(map=data['map'], map_file=data['map_file'], n=int(data['n']),
                   goal_source=data['goal_source'], seeds=int(data['seeds']),
                   kicks=[int(k) for k in data['kicks']],
                   matrix_seconds=float(data['matrix_seconds']),
                   neighbours_seconds=float(data['neighbours_seconds']),
                   starts={k: StartCurve.from_dict(v) for k, v in data['starts'].items()},
                   reference=float(data['reference']),
                   reference_source=data['reference_source'], lkh_length=data['lkh_length'],
                   lkh_seconds=data['lkh_seconds'])


@dataclass
class InitAblationResult:
    """The initial-tour ablation: a row per map and goal count, and PDM means per start."""

    budgets: list[int]
    starts: list[str]
    rows: list[InitAblationRow]
    machine: dict[str, Any] = field(default_factory=dict)
    command: str = ''
    total_seconds: float = math.nan
    refine: str = 'geodesic'  # the refinement: 'geodesic' (goal matrix) or 'sparse'

    def means(self) -> dict[int, dict[str, list[float]]]:
        """Goal count -> start -> PDM per budget, averaged over the maps of that count."""
        out: dict[int, dict[str, list[float]]] = {}
        for n in sorted({r.n for r in self.rows}):
            rows = [r for r in self.rows if r.n == n]
            out[n] = {s: [float(v) for v in np.mean([r.starts[s].pdm for r in rows], axis=0)]
                      for s in self.starts}
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``ablation_init.json``."""
        return {'command': self.command, 'machine': dict(self.machine),
                'total_seconds': self.total_seconds, 'refine': self.refine,
                'budgets_per_goal': list(self.budgets),
                'starts': list(self.starts), 'rows': [r.to_dict() for r in self.rows],
                'mean_pdm': {str(n): v for n, v in self.means().items()}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InitAblationResult:
        """Inverse of :meth:`to_dict`."""
        return cls(budgets=[int(b) for b in data['budgets_per_goal']],
                   starts=list(data['starts']),
                   rows=[InitAblationRow.from_dict(r) for r in data['rows']],
                   machine=dict(data['machine']), command=data['command'],
                   total_seconds=float(data['total_seconds']),
                   refine=data.get('refine', 'geodesic'))


@dataclass
class ProcessPlan:
    """
    One request of ``--large-n``, planned in a fresh process.

    ``case`` is the part of the run it belongs to (``scaling``, ``compare``, ``square``);
    ``solver`` ``planner`` or ``lkh`` (LKH-3 on the goal coordinates); ``refine`` the requested
    mode and ``refine_used`` the one that ran. ``seconds`` is the plan time (the sum of
    ``Tour.timings``; LKH-3: its solve), ``timings`` its split. Memory (MiB) is the process's
    ``ru_maxrss`` after the warm-up (``baseline``), after the precompute and after the plan
    (``peak``, nothing subtracted). ``shared``: the same job as an earlier row (same map, goals,
    resolved mode and seed), whose figures it repeats instead of planning again.
    """

    case: str
    map: str  # noqa: A003 (the results.json key)
    n: int
    goal_seed: int
    solver: str
    refine: str
    refine_used: str
    seed: int
    length: float
    seconds: float
    timings: dict[str, float]
    som_epochs: int
    precompute_seconds: float
    baseline_rss_mb: float
    precompute_rss_mb: float
    peak_rss_mb: float
    process_seconds: float
    load_average: list[float | None]
    shared: bool = False
    pdm: float = math.nan

    @property
    def group(self) -> str:
        """Key of the goal set: plans of one group share their reference."""
        return f'{self.map}/{self.n}/{self.goal_seed}'

    def to_dict(self) -> dict[str, Any]:
        """JSON object of this plan."""
        return {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v)
                for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ProcessPlan:
        """Inverse of :meth:`to_dict`."""
        out = cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})
        out.timings = _floats(out.timings)
        return out


@dataclass
class LargeNResult:
    """
    ``--large-n``: every fresh-process plan, the references, the curve and the targets.

    ``references`` maps a plan group (:attr:`ProcessPlan.group`) to its reference: ``length``,
    ``source`` (``lkh`` for LKH-3 on the exact goal matrix, else ``best seen``: the best tour of
    any method in the run), ``tours`` (how many distinct tours of the goal set the run planned)
    and the LKH-3 figures where it ran. ``targets`` maps a target's name
    to its figures and ``met``.
    """

    plans: list[ProcessPlan]
    references: dict[str, dict[str, Any]]
    scaling: GoalScaling
    targets: dict[str, dict[str, Any]]
    options: dict[str, Any]
    machine: dict[str, Any] = field(default_factory=dict)
    command: str = ''
    total_seconds: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``large_n.json``."""
        return {'command': self.command, 'machine': dict(self.machine),
                'options': dict(self.options), 'total_seconds': self.total_seconds,
                'targets': self.targets, 'scaling': self.scaling.to_dict(),
                'references': self.references, 'plans': [p.to_dict() for p in self.plans]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LargeNResult:
        """Inverse of :meth:`to_dict`."""
        return cls(plans=[ProcessPlan.from_dict(p) for p in data['plans']],
                   references=dict(data['references']),
                   scaling=GoalScaling.from_dict(data['scaling']),
                   targets=dict(data['targets']), options=dict(data['options']),
                   machine=dict(data['machine']), command=data['command'],
                   total_seconds=float(data['total_seconds']))
