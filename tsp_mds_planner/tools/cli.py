"""
Command line planner ``tsp_mds_plan``: plan a tour on a map file, print it or its JSON.

The map is our map YAML, a CTU text format or a map_server YAML (image + resolution + origin,
converted to polygons as the node converts an ``OccupancyGrid``; ``--free-threshold``,
``--min-obstacle-area`` and ``--simplify-tolerance`` control that conversion).

Exit codes: 0 success, 2 bad input, a map the planner cannot handle included (one
``error: ...`` line on stderr), 1 an internal error (one ``error: internal error ...`` line).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Sequence

from ..errors import PlannerInputError
from ..io.map_files import load_goals, load_map, load_robots
from ..io.occupancy_grid import AUTO_SIMPLIFY_MIN, DEFAULT_FREE_THRESHOLD
from ..params import MapParams, REFINE_MODES, SolverParams
from ..planner import FleetTour, OBJECTIVES, TourPlanner


class CliArgumentParser(argparse.ArgumentParser):
    """argparse with the package's one-line error convention (exit code 2)."""

    def error(self, message: str):
        self.exit(2, f'error: {message}\n')


def _point(text: str) -> tuple[float, float]:
    """``X,Y`` as a pair of finite floats (argparse type)."""
    parts = text.split(',')
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not X,Y (two numbers)') from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f'{text!r} is not a finite point')
    return x, y


def parse_robots(text: str) -> list[tuple[float, float]]:
    """``X,Y[;X,Y...]`` as a list of finite points (argparse type)."""
    return [_point(part.strip()) for part in text.split(';')]


def build_parser() -> argparse.ArgumentParser:
    """Return the ``tsp_mds_plan`` argument parser."""
    p = CliArgumentParser(
        prog='tsp_mds_plan',
        description='Plan a short collision-free tour through goals in a polygonal map, closed, '
                    'open or to a fixed end (SOM on an MDS embedding of geodesic distances).')
    p.add_argument('--map', required=True, metavar='MAP',
                   help='map file: our YAML, a map_server YAML, or a CTU text format')
    p.add_argument('--goals', metavar='GOALS',
                   help="goals file (YAML 'goals:' list or 'x y' lines); default: the map's goals")
    p.add_argument('--refine', choices=REFINE_MODES, default=SolverParams.refine,
                   help='tour refinement (default: %(default)s)')
    p.add_argument('--embedding-dim', type=int, default=MapParams.embedding_dim, metavar='M',
                   help='dimension of the MDS embedding (default: %(default)s)')
    p.add_argument('--robot-radius', type=float, default=0.0, metavar='R',
                   help='inflate obstacles / shrink the boundary by R metres (default: 0)')
    p.add_argument('--max-map-vertices', type=int, default=MapParams.max_map_vertices,
                   metavar='N', help='reject maps with more free-space vertices '
                                     '(default: %(default)s)')
    p.add_argument('--max-precompute-memory', type=int,
                   default=MapParams.max_precompute_memory, metavar='MIB',
                   help='reject maps whose precompute needs more memory than this by its '
                        'estimate (MiB; 0: no limit; default: %(default)s)')
    grid = p.add_argument_group('map_server maps (occupancy grid conversion)')
    # Defaults are filled in by run(): an option given for a polygon map is refused, not ignored.
    grid.add_argument('--free-threshold', type=int, metavar='T',
                      help='cells with occupancy 0..T are free '
                           f'(default: {DEFAULT_FREE_THRESHOLD})')
    grid.add_argument('--min-obstacle-area', type=float, metavar='A',
                      help='drop obstacles smaller than A square metres (default: 0)')
    grid.add_argument('--simplify-tolerance', type=float, metavar='D',
                      help='outline simplification tolerance in metres (default: one cell, '
                           f'at least {AUTO_SIMPLIFY_MIN:g} m)')
    p.add_argument('--min-component-area', type=float, default=MapParams.min_component_area,
                   metavar='A', help='drop free-space components smaller than this (m^2; '
                                     'default: 0)')
    p.add_argument('--skip-unreachable', action='store_true',
                   help='plan the goals reachable from goal 0 and list the others as skipped '
                        '(default: reject the request)')
    ends = p.add_argument_group('start and end (default: a closed tour from goal 0)')
    ends.add_argument('--start', type=_point, metavar='X,Y',
                      help='begin the tour here (an extra point, not a goal)')
    end = ends.add_mutually_exclusive_group()
    end.add_argument('--open', action='store_true',
                     help='end at whichever goal makes the tour shortest (no way back)')
    end.add_argument('--end', type=_point, metavar='X,Y', help='end the tour here')
    fleet = p.add_argument_group('several robots (each robot starts at its own pose; excludes '
                                 '--start and --end)')
    robots = fleet.add_mutually_exclusive_group()
    robots.add_argument('--robots', type=parse_robots, metavar='X,Y[;X,Y...]',
                        help="the robots' starts; every tour is closed, or open with --open")
    robots.add_argument('--robots-file', metavar='F',
                        help='YAML robots: [{start: [x, y], end_mode: closed|open|fixed, '
                             'end: [x, y]}]')
    fleet.add_argument('--objective', choices=OBJECTIVES,
                       help='minmax: the longest tour as short as possible (default); minsum: '
                            'the sum of the tours')
    p.add_argument('--seed', type=int, default=0, metavar='S',
                   help='seed of all random choices (default: 0)')
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    p.add_argument('--plot', metavar='OUT.png',
                   help='write a PNG of map, goals and tour to this file (written as named)')
    return p


def run(args: argparse.Namespace) -> dict:
    """Plan for parsed arguments; return the JSON-ready result."""
    if args.plot:
        from .plotting import check_output_path
        try:
            check_output_path(args.plot)  # before the work, not after it
        except PlannerInputError as err:
            raise PlannerInputError(f'--plot {err}') from None
    grid_options = {name: value for name, value in (
        ('free_threshold', args.free_threshold), ('min_obstacle_area', args.min_obstacle_area),
        ('simplify_tolerance', args.simplify_tolerance)) if value is not None}
    map_params = MapParams(embedding_dim=args.embedding_dim, robot_radius=args.robot_radius,
                           max_map_vertices=args.max_map_vertices,
                           max_precompute_memory=args.max_precompute_memory,
                           min_component_area=args.min_component_area)
    map_file = load_map(args.map, max_map_vertices=map_params.max_map_vertices, **grid_options)
    if map_file.grid is None and grid_options:
        option = '--' + next(iter(grid_options)).replace('_', '-')
        raise PlannerInputError(f'{option} applies to map_server maps only; {args.map} is a '
                                f'polygon map')
    fleet = _fleet(args)
    goals = load_goals(args.goals) if args.goals else map_file.goals
    if goals is None:
        raise PlannerInputError(f'{args.map}: the map has no goals; give --goals')
    solver = SolverParams(refine=args.refine, seed=args.seed,
                          unreachable_goals='skip' if args.skip_unreachable else 'reject')
    t0 = time.perf_counter()
    planner = TourPlanner.from_rings(map_file.boundary, map_file.obstacles, map_params,
                                     frame_id=map_file.frame_id)
    pmap = planner.map
    precompute_s = time.perf_counter() - t0
    if fleet is not None:
        return _run_fleet(args, planner, goals, solver, fleet, precompute_s)
    t0 = time.perf_counter()
    end_mode = 'fixed' if args.end is not None else ('open' if args.open else 'closed')
    tour = planner.plan(goals, solver, start=args.start, end_mode=end_mode, end=args.end)
    plan_s = time.perf_counter() - t0
    if args.plot:
        from .plotting import plot_tour
        plot_tour(args.plot, pmap, tour.goals, tour.path, tour.order,
                  title=f'{args.map}: {len(tour.order)} goals, length {tour.length:.2f} m '
                        f'(refine={tour.refine})')
    return {
        'order': tour.order.tolist(),
        'refine': tour.refine,
        'skipped': list(tour.skipped),
        'length': tour.length,
        'start': None if tour.start is None else tour.start.tolist(),
        'end_mode': tour.end_mode,
        'end': None if tour.end is None else tour.end.tolist(),
        'path': tour.path.tolist(),
        'precompute_s': precompute_s,
        'plan_s': plan_s,
        'map': {'vertices': pmap.num_vertices, 'obstacles': pmap.num_obstacles},
        'embedding': {'dim': map_params.embedding_dim, 'stress': planner.stress},
    }


def _fleet(args: argparse.Namespace) -> tuple[list, list[str], list] | None:
    """Return ``--robots`` / ``--robots-file`` as (starts, end modes, ends), or None."""
    option = '--robots' if args.robots is not None else '--robots-file'
    if args.robots is None and not args.robots_file:
        if args.objective is not None:
            raise PlannerInputError('--objective applies to several robots: give --robots or '
                                    '--robots-file')
        return None
    if args.start is not None or args.end is not None:
        which = '--start' if args.start is not None else '--end'
        raise PlannerInputError(f'{option} excludes {which}: each robot starts at its own pose')
    default = 'open' if args.open else 'closed'
    if args.robots is not None:
        return args.robots, [default] * len(args.robots), [None] * len(args.robots)
    robots = load_robots(args.robots_file)
    for i, mode in enumerate(robots.end_modes):
        if args.open and mode not in (None, 'open'):
            raise PlannerInputError(f"--open makes every robot's tour open, but robot {i} in "
                                    f'{args.robots_file} has end_mode {mode}')
    return (robots.starts.tolist(), [mode or default for mode in robots.end_modes],
            robots.ends)


def _run_fleet(args: argparse.Namespace, planner: TourPlanner, goals, solver: SolverParams,
               fleet: tuple[list, list[str], list], precompute_s: float) -> dict:
    """Plan the robots' tours; return the JSON-ready result."""
    starts, modes, ends = fleet
    t0 = time.perf_counter()
    tours = planner.plan_fleet(goals, starts, solver, end_modes=modes, ends=ends,
                               objective=args.objective or OBJECTIVES[0])
    plan_s = time.perf_counter() - t0
    if args.plot:
        from .plotting import plot_fleet
        plot_fleet(args.plot, planner.map, tours.goals, [t.path for t in tours.tours],
                   title=f'{args.map}: {len(tours.tours)} robots, {tours.objective} '
                         f'{_objective_value(tours):.2f} m (refine={tours.refine})')
    return {
        'robots': [{'order': t.order.tolist(), 'length': t.length, 'path': t.path.tolist(),
                    'end_mode': t.end_mode, 'start': t.start.tolist(),
                    'end': None if t.end is None else t.end.tolist()} for t in tours.tours],
        'makespan': tours.makespan,
        'total_length': tours.total_length,
        'skipped': list(tours.skipped),
        'objective': tours.objective,
        'refine': tours.refine,
        'precompute_s': precompute_s,
        'plan_s': plan_s,
        'map': {'vertices': planner.map.num_vertices, 'obstacles': planner.map.num_obstacles},
        'embedding': {'dim': planner.params.embedding_dim, 'stress': planner.stress},
    }


def _objective_value(tours: FleetTour) -> float:
    return tours.makespan if tours.objective == 'minmax' else tours.total_length


def _fleet_summary(result: dict, args: argparse.Namespace) -> str:
    lines = [f'map {args.map}: {result["map"]["vertices"]} vertices, '
             f'{result["map"]["obstacles"]} obstacles',
             f'{len(result["robots"])} robots ({result["objective"]}, refine='
             f'{_refine_text(result, args)}): makespan {result["makespan"]:.3f} m, total '
             f'{result["total_length"]:.3f} m (exact geodesic)']
    for i, robot in enumerate(result['robots']):
        order = robot['order']
        shown = ' '.join(map(str, order[:30])) + (' ...' if len(order) > 30 else '')
        lines.append(f'robot {i} ({_driven(robot)}): {len(order)} goals, '
                     f'{robot["length"]:.3f} m: {shown}')
    if result['skipped']:
        lines.append(f'skipped (reachable by no robot): {result["skipped"]}')
    lines.append(f'precompute {result["precompute_s"]:.3f} s, plan {result["plan_s"]:.3f} s')
    return '\n'.join(lines)


def _summary(result: dict, args: argparse.Namespace) -> str:
    order = result['order']
    shown = ' '.join(map(str, order[:40])) + (' ...' if len(order) > 40 else '')
    return '\n'.join([
        f'map {args.map}: {result["map"]["vertices"]} vertices, '
        f'{result["map"]["obstacles"]} obstacles',
        f'embedding: dim {result["embedding"]["dim"]}, stress {result["embedding"]["stress"]:.4f}',
        f'tour ({len(order)} goals, refine={_refine_text(result, args)}): {shown}',
        *([f'skipped (not reachable from the start): {result["skipped"]}'] if result['skipped']
          else []),
        f'length {result["length"]:.3f} m (exact geodesic, {_driven(result)})',
        f'precompute {result["precompute_s"]:.3f} s, plan {result["plan_s"]:.3f} s',
    ])


def _refine_text(result: dict, args: argparse.Namespace) -> str:
    """Return the refinement that ran, e.g. ``geodesic`` or ``auto: sparse``."""
    ran = result['refine']
    return ran if args.refine == ran else f'{args.refine}: {ran}'


def _driven(result: dict) -> str:
    """Return what the length covers, e.g. ``closed`` or ``open from (1, 2)``."""
    def at(point):
        return f'({point[0]:g}, {point[1]:g})'

    text = result['end_mode'] + (f' from {at(result["start"])}' if result['start'] else '')
    return text + (f' to {at(result["end"])}' if result['end'] else '')


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tsp_mds_plan``."""
    args = build_parser().parse_args(argv)
    try:
        result = run(args)
    except PlannerInputError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    except ImportError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    except Exception as err:  # noqa: B902 - a bug: one line, not a traceback
        text = ' '.join(str(err).split()) or 'no message'
        print(f'error: internal error ({type(err).__name__}: {text}); please report it',
              file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        print(_fleet_summary(result, args) if 'robots' in result else _summary(result, args))
    return 0


if __name__ == '__main__':
    sys.exit(main())
