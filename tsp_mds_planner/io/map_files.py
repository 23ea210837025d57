"""
Reading polygon maps and goal lists from files (ROS-free: numpy, PyYAML; Pillow for images).

Map files
---------
*Map YAML* (units: metres)::

    frame_id: map            # optional, default 'map'
    boundary: [[x, y], ...]  # required; either orientation; the closing point is optional
    obstacles:               # optional; one ring per obstacle, same rules as the boundary
      - [[x, y], ...]
    goals: [[x, y], ...]     # optional

*map_server YAML* (``image``, ``resolution``, ``origin``, ``negate``, ``occupied_thresh``,
``free_thresh``, optional ``mode``), detected by its ``image`` key: the image is read into an
occupancy grid exactly as nav2_map_server does (:mod:`~tsp_mds_planner.io.map_server`) and
converted to polygons by :func:`~tsp_mds_planner.io.occupancy_grid.grid_to_polygons`, the code
the node uses for an ``OccupancyGrid``, so both give the same polygons. Such a map has no goals
and is in frame ``map``.

*CTU text formats* (the maps of the Czech Technical University group), detected by content: a
file whose first non-blank line starts with ``[`` is read as one of them, anything else as YAML.

- Simple format: optional ``[SCALE]`` followed by one factor (file units to metres, default 1.0);
  ``[BORDER]`` then one ``x y`` line per boundary vertex; each ``[OBSTACLE]`` then the ``x y``
  lines of one obstacle.
- Indexed format: ``[INFO]`` (``KEY=VALUE`` lines, ignored), ``[MAP_POINTS]`` with ``id x y``
  lines, ``[MAP_BORDER]`` with one point id per line, each ``[MAP_OBSTACLE]`` with one point id per
  line, optional ``[CITY_POINTS]`` with ``id x y [reward]`` lines, which become the goals (in file
  order; rewards are ignored). Other sections (convex partitions, visibility graphs, meshes) are
  precomputed geometry and are skipped. The format stores no scale; the published maps are in
  centimetres, so coordinates are multiplied by ``INDEXED_FORMAT_SCALE`` (0.01) to get metres.

Only the *structure* is checked here (the right keys, sections and shapes, every point a pair of
numbers of magnitude at most ``MAX_ABS_COORDINATE``). NaN/inf coordinates, too few points,
self-intersections etc. pass through and are rejected by
:class:`~tsp_mds_planner.geometry.polygon_map.PolygonMap`. Rings are returned as written
(orientation untouched) except that a repeated closing point is dropped.

Goals files
-----------
Either YAML with a ``goals:`` list (a map YAML with goals works too), or text with one goal per
line as ``x y``, ``x,y`` or ``x, y``; ``#`` starts a comment (whole-line or trailing) and blank
lines are ignored. A CTU map file with ``[CITY_POINTS]`` is accepted as well.

Robots files
------------
YAML with a ``robots:`` list, one entry per robot (``tsp_mds_plan --robots-file``)::

    robots:
      - start: [x, y]         # required
        end_mode: closed      # optional: closed, open or fixed (default: closed; open with
                              # the CLI's --open)
        end: [x, y]           # with end_mode fixed only, and then required

Files larger than ``MAX_TEXT_BYTES`` are refused. Every problem raises
:class:`~tsp_mds_planner.errors.InvalidMapError` or
:class:`~tsp_mds_planner.errors.InvalidGoalsError` with one line of the form
``<source>: <location>: <problem>``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import re
from typing import Any, Callable, NamedTuple

import numpy as np

from .map_server import grid_from_yaml_data, is_map_server_yaml, OccupancyGridMap
from .occupancy_grid import (DEFAULT_FREE_THRESHOLD, DEFAULT_SIMPLIFY_TOLERANCE, grid_to_polygons,
                             GridPolygons)
from .text_files import (ErrorType, fail, first_content_line, load_yaml, MAX_INT_CHARS,
                         MAX_TEXT_BYTES, read_text, short)
from ..errors import InvalidGoalsError, InvalidMapError
from ..geometry.limits import MAX_ABS_COORDINATE
from ..geometry.rings import open_ring

__all__ = [
    'INDEXED_FORMAT_SCALE',
    'MAP_KEYS',
    'MAX_ABS_COORDINATE',
    'MAX_TEXT_BYTES',
    'MapFile',
    'ROBOT_END_MODES',
    'RobotsFile',
    'load_goals',
    'load_robots',
    'load_map',
    'parse_goals_text',
    'parse_map_dict',
    'parse_map_text',
]

#: Top-level keys of a map YAML.
MAP_KEYS = ('frame_id', 'boundary', 'obstacles', 'goals')

#: Factor applied to the CTU indexed format, which stores no scale: its maps are in centimetres.
INDEXED_FORMAT_SCALE = 0.01


_SIMPLE_SECTIONS = ('SCALE', 'BORDER', 'OBSTACLE')
# A section name that only the indexed format has; any of them makes a file indexed.
_INDEXED_MARKERS = frozenset({'INFO', 'MAP_POINTS', 'MAP_BORDER', 'MAP_OBSTACLE', 'CITY_POINTS'})

# Strict number syntax for text formats (float() would also take '1_000' or ' 1').
_NUMBER_RE = re.compile(
    r'[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?)', re.IGNORECASE)
_INT_RE = re.compile(r'[+-]?\d+')
_GOAL_SEPARATOR_RE = re.compile(r'\s*,\s*|\s+')
_SECTION_RE = re.compile(r'\[([A-Za-z0-9_]+)\]')


@dataclass(frozen=True, eq=False)  # eq=False: comparing ndarray fields would raise
class MapFile:
    """
    The content of a map file, structurally checked but not yet validated geometrically.

    Attributes
    ----------
    boundary:
        (k, 2) float64 outer ring, as written (orientation untouched, a repeated closing point
        removed).
    obstacles:
        One (k, 2) float64 ring per obstacle, same rules as the boundary.
    goals:
        (n, 2) float64 goals, or None if the file has none (an empty list counts as none).
    frame_id:
        Frame the coordinates are given in.
    source:
        Where the map came from (the path, for messages).
    grid:
        For a map_server map, the occupancy grid read from its image (else None).
    conversion:
        For a map_server map, the grid-to-polygons result with its statistics (else None).

    """

    boundary: np.ndarray
    obstacles: tuple[np.ndarray, ...]
    goals: np.ndarray | None
    frame_id: str = 'map'
    source: str = '<map>'
    grid: OccupancyGridMap | None = None
    conversion: GridPolygons | None = None


# --------------------------------------------------------------------------------------------
# Helpers


def _is_number(value: Any) -> bool:
    # bool is an int subclass, but `true` as a coordinate is surely a mistake.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_points(value: Any, where: str, source: str, error: ErrorType) -> np.ndarray:
    """Convert a YAML list of [x, y] pairs to an (k, 2) float64 array."""
    if not isinstance(value, (list, tuple)):
        fail(error, source, where, f'expected a list of [x, y] points, got {short(value)}')
    points = np.empty((len(value), 2), dtype=np.float64)
    for i, point in enumerate(value):
        if not (isinstance(point, (list, tuple)) and len(point) == 2
                and all(_is_number(c) for c in point)):
            fail(error, source, f'{where}[{i}]',
                 f'expected a pair of numbers [x, y], got {short(point)}')
        try:
            points[i] = (float(point[0]), float(point[1]))
        except OverflowError:  # a YAML integer too large for a float
            fail(error, source, f'{where}[{i}]', f'coordinate out of range: {short(point)}')
    _check_magnitude(points, source, error, lambda i: f'{where}[{i}]')
    return points


def _check_magnitude(points: np.ndarray, source: str, error: ErrorType,
                     where: Callable[[int], str]) -> None:
    """Refuse finite coordinates so large that the geometry would overflow."""
    with np.errstate(invalid='ignore'):
        huge = np.isfinite(points) & (np.abs(points) > MAX_ABS_COORDINATE)
    if huge.any():
        i = int(np.nonzero(huge.any(axis=1))[0][0])
        fail(error, source, where(i),
             f'coordinate {short(points[i].tolist())} out of range: |x|, |y| must be at most '
             f'{MAX_ABS_COORDINATE:g} m (larger values overflow the geometry)')


def _check_keys(data: Any, source: str, error: ErrorType) -> None:
    """Require a mapping whose keys are all map keys (a typo must not be silently ignored)."""
    if data is None:
        fail(error, source, None, "empty file, expected a mapping with a 'boundary' key")
    if not isinstance(data, dict):
        fail(error, source, None,
             f"expected a mapping with a 'boundary' key at the top level, got {short(data)}")
    unknown = [key for key in data if key not in MAP_KEYS]
    if unknown:
        fail(error, source, None,
             f'unknown key {short(unknown[0])} (allowed keys: {", ".join(MAP_KEYS)})')


def _parse_goal_list(value: Any, source: str, error: ErrorType) -> np.ndarray | None:
    """Parse the value of a ``goals`` key; None or an empty list means no goals."""
    if value is None:
        return None
    goals = _as_points(value, 'goals', source, error)
    return goals if len(goals) else None


def parse_map_dict(data: Any, source: str = '<map>') -> MapFile:
    """
    Build a :class:`MapFile` from parsed map YAML (see the module docstring for the keys).

    Raises :class:`InvalidMapError` naming ``source`` and the offending key or point.
    """
    _check_keys(data, source, InvalidMapError)
    frame_id = data.get('frame_id', 'map')
    if not isinstance(frame_id, str) or not frame_id.strip():
        fail(InvalidMapError, source, 'frame_id',
             f'expected a non-empty string, got {short(frame_id)}')
    if data.get('boundary') is None:
        fail(InvalidMapError, source, None, "missing key 'boundary' (a list of [x, y] points)")
    boundary = open_ring(
        _as_points(data['boundary'], 'boundary', source, InvalidMapError))
    raw_obstacles = data.get('obstacles')
    if raw_obstacles is None:  # `obstacles:` with nothing after it
        raw_obstacles = []
    if not isinstance(raw_obstacles, (list, tuple)):
        fail(InvalidMapError, source, 'obstacles',
             f'expected a list of rings (lists of [x, y] points), got {short(raw_obstacles)}')
    obstacles = tuple(
        open_ring(_as_points(ring, f'obstacles[{i}]', source, InvalidMapError))
        for i, ring in enumerate(raw_obstacles))
    goals = _parse_goal_list(data.get('goals'), source, InvalidMapError)
    return MapFile(boundary=boundary, obstacles=obstacles, goals=goals, frame_id=frame_id,
                   source=source)


# --------------------------------------------------------------------------------------------
# CTU text formats


@dataclass
class _Section:
    name: str
    line: int                             # 1-based line of the header
    rows: list[tuple[int, list[str]]]     # (1-based line, tokens)


def _split_sections(text: str, source: str) -> list[_Section]:
    sections: list[_Section] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith('#'):
            continue
        if stripped.startswith('['):
            match = _SECTION_RE.fullmatch(stripped)
            if not match:
                fail(InvalidMapError, source, f'line {number}',
                     f'malformed section header {short(stripped)}')
            sections.append(_Section(match.group(1).upper(), number, []))
        elif not sections:
            fail(InvalidMapError, source, f'line {number}',
                 f'data before the first [SECTION] header: {short(stripped)}')
        else:
            sections[-1].rows.append((number, stripped.split()))
    return sections


def _number(token: str, where: str, source: str, what: str,
            error: ErrorType = InvalidMapError) -> float:
    if not _NUMBER_RE.fullmatch(token):
        fail(error, source, where, f'expected {what}, got {short(token)}')
    value = float(token)
    if math.isinf(value) and 'inf' not in token.lower():
        fail(error, source, where, f'{what[2:] if what.startswith("a ") else what} '
                                   f'{short(token)} overflows a double')
    return value


def _is_id(token: str) -> bool:
    """Return True if ``token`` is a CTU point id: an integer literal of reasonable length."""
    return len(token) <= MAX_INT_CHARS and _INT_RE.fullmatch(token) is not None


def _xy_rows(section: _Section, source: str, allowed: tuple[int, ...],
             expected: str) -> list[tuple[int, list[float]]]:
    """Parse rows of numbers with one of the ``allowed`` column counts."""
    out = []
    for number, tokens in section.rows:
        where = f'line {number}'
        if len(tokens) not in allowed:
            fail(InvalidMapError, source, where,
                 f'[{section.name}]: expected {expected!r}, got {short(" ".join(tokens))}')
        values = [_number(token, where, source, f'a number in [{section.name}]')
                  for token in tokens]
        out.append((number, values))
    return out


def _ring(rows: list[list[float]], scale: float, source: str = '<map>',
          what: str = 'ring') -> np.ndarray:
    ring = np.asarray(rows, dtype=np.float64).reshape(-1, 2) * scale
    _check_magnitude(ring, source, InvalidMapError, lambda i: f'{what} point {i}')
    return open_ring(ring)


def _parse_simple(sections: list[_Section], source: str) -> MapFile:
    scale = 1.0
    boundary = None
    obstacles = []
    seen_scale = False
    for section in sections:
        where = f'line {section.line}'
        if section.name not in _SIMPLE_SECTIONS:
            fail(InvalidMapError, source, where,
                 f'unknown section [{section.name}] (allowed: '
                 + ', '.join(f'[{name}]' for name in _SIMPLE_SECTIONS) + ')')
        if section.name == 'SCALE':
            if seen_scale:
                fail(InvalidMapError, source, where, 'more than one [SCALE] section')
            seen_scale = True
            tokens = [token for _, row in section.rows for token in row]
            if len(tokens) != 1:
                fail(InvalidMapError, source, where,
                     f'[SCALE]: expected one factor, got {short(" ".join(tokens))}')
            scale = _number(tokens[0], where, source, 'a number in [SCALE]')
            # The scale is how the loader reads every coordinate, so check it here.
            if not (math.isfinite(scale) and scale > 0.0):
                fail(InvalidMapError, source, where,
                     f'[SCALE]: expected a positive finite factor, got {tokens[0]!r}')
            continue
        rows = [values for _, values in _xy_rows(section, source, (2,), 'x y')]
        if section.name == 'BORDER':
            if boundary is not None:
                fail(InvalidMapError, source, where, 'more than one [BORDER] section')
            boundary = rows
        else:
            obstacles.append(rows)
    if boundary is None:
        fail(InvalidMapError, source, None, 'no [BORDER] section')
    return MapFile(boundary=_ring(boundary, scale, source, '[BORDER]'),
                   obstacles=tuple(_ring(rows, scale, source, f'[OBSTACLE] {i}')
                                   for i, rows in enumerate(obstacles)),
                   goals=None, frame_id='map', source=source)


def _parse_indexed(sections: list[_Section], source: str) -> MapFile:
    scale = INDEXED_FORMAT_SCALE
    points: dict[int, tuple[float, float]] = {}
    rings: list[tuple[_Section, list[tuple[int, int]]]] = []  # (section, [(line, id)])
    goals: list[list[float]] | None = None
    seen: set[str] = set()
    for section in sections:
        where = f'line {section.line}'
        if section.name in ('MAP_POINTS', 'MAP_BORDER', 'CITY_POINTS', 'INFO'):
            if section.name in seen:
                fail(InvalidMapError, source, where, f'more than one [{section.name}] section')
            seen.add(section.name)
        if section.name == 'MAP_POINTS':
            for number, tokens in section.rows:
                if len(tokens) != 3 or not _is_id(tokens[0]):
                    fail(InvalidMapError, source, f'line {number}',
                         f"[MAP_POINTS]: expected 'id x y', got {short(' '.join(tokens))}")
                point_id = int(tokens[0])
                if point_id in points:
                    fail(InvalidMapError, source, f'line {number}',
                         f'[MAP_POINTS]: duplicate point id {point_id}')
                points[point_id] = (
                    _number(tokens[1], f'line {number}', source, 'a number in [MAP_POINTS]'),
                    _number(tokens[2], f'line {number}', source, 'a number in [MAP_POINTS]'))
        elif section.name in ('MAP_BORDER', 'MAP_OBSTACLE'):
            ids = []
            for number, tokens in section.rows:
                if len(tokens) != 1 or not _is_id(tokens[0]):
                    fail(InvalidMapError, source, f'line {number}',
                         f'[{section.name}]: expected one point id, '
                         f'got {short(" ".join(tokens))}')
                ids.append((number, int(tokens[0])))
            rings.append((section, ids))
        elif section.name == 'CITY_POINTS':
            rows = _xy_rows(section, source, (3, 4), 'id x y [reward]')
            goals = [values[1:3] for _, values in rows]
        # Every other section ([INFO], convex regions, visibility graphs, meshes) is skipped.
    if 'MAP_BORDER' not in seen:
        fail(InvalidMapError, source, None, 'no [MAP_BORDER] section')

    def resolve(section: _Section, ids: list[tuple[int, int]]) -> np.ndarray:
        rows = []
        for number, point_id in ids:
            if point_id not in points:
                fail(InvalidMapError, source, f'line {number}',
                     f'[{section.name}]: unknown point id {point_id} (not in [MAP_POINTS])')
            rows.append(points[point_id])
        return _ring(rows, scale, source, f'[{section.name}] starting at line {section.line}')

    boundary = next(resolve(s, ids) for s, ids in rings if s.name == 'MAP_BORDER')
    obstacles = tuple(resolve(s, ids) for s, ids in rings if s.name == 'MAP_OBSTACLE')
    goal_array = None
    if goals:
        goal_array = np.asarray(goals, dtype=np.float64).reshape(-1, 2) * scale
        _check_magnitude(goal_array, source, InvalidMapError, lambda i: f'[CITY_POINTS] {i}')
    return MapFile(boundary=boundary, obstacles=obstacles, goals=goal_array, frame_id='map',
                   source=source)


def parse_map_text(text: str, source: str = '<map>') -> MapFile:
    """
    Parse the text of a map file: CTU text format if it starts with ``[``, YAML otherwise.

    Raises :class:`InvalidMapError` naming ``source`` and the offending line, key or point.
    """
    if first_content_line(text).startswith('['):
        sections = _split_sections(text, source)
        names = {section.name for section in sections}
        if names & _INDEXED_MARKERS:
            return _parse_indexed(sections, source)
        return _parse_simple(sections, source)
    return parse_map_dict(load_yaml(text, source, InvalidMapError), source)


def load_map(path: str | os.PathLike, *, free_threshold: int = DEFAULT_FREE_THRESHOLD,
             min_obstacle_area: float = 0.0,
             simplify_tolerance: float = DEFAULT_SIMPLIFY_TOLERANCE,
             max_map_vertices: int | None = None,
             cancelled: Callable[[], bool] | None = None) -> MapFile:
    """
    Load a map file (map YAML, map_server YAML or a CTU text format, detected by content).

    CTU indexed-format coordinates are multiplied by :data:`INDEXED_FORMAT_SCALE` (0.01, the
    published maps are in centimetres); the simple format uses its ``[SCALE]`` (default 1.0).

    The keyword arguments apply to map_server maps only and are passed to
    :func:`~tsp_mds_planner.io.occupancy_grid.grid_to_polygons` (see there); the other formats
    ignore them. Raises :class:`InvalidMapError` whose message starts with the path.
    """
    source, text = read_text(path, InvalidMapError)
    if first_content_line(text).startswith('['):
        return parse_map_text(text, source)
    data = load_yaml(text, source, InvalidMapError)
    if not is_map_server_yaml(data):
        return parse_map_dict(data, source)
    grid = grid_from_yaml_data(data, source)
    try:
        polygons = grid_to_polygons(grid.cells, grid.resolution, grid.origin,
                                    free_threshold=free_threshold,
                                    min_obstacle_area=min_obstacle_area,
                                    simplify_tolerance=simplify_tolerance,
                                    max_map_vertices=max_map_vertices, cancelled=cancelled)
    except InvalidMapError as err:
        raise InvalidMapError(f'{source}: {err}') from None
    return MapFile(boundary=polygons.boundary, obstacles=polygons.obstacles, goals=None,
                   frame_id=grid.frame_id, source=source, grid=grid, conversion=polygons)


# --------------------------------------------------------------------------------------------
# Goals


def parse_goals_text(text: str, source: str = '<goals>') -> np.ndarray:
    """
    Parse a goals file's text: YAML with a ``goals:`` list, a CTU map, or ``x y`` lines.

    Text lines hold ``x y``, ``x,y`` or ``x, y``; ``#`` comments and blank lines are ignored.
    Returns an (n, 2) float64 array with n >= 1; raises :class:`InvalidGoalsError`.
    """
    first = first_content_line(text)
    if not first:
        fail(InvalidGoalsError, source, None, 'no goals (the file is empty or only comments)')
    first_token = _GOAL_SEPARATOR_RE.split(first.split('#', 1)[0].strip(), maxsplit=1)[0]
    if _NUMBER_RE.fullmatch(first_token):
        return _parse_goal_lines(text, source)
    if first.startswith('['):
        goals = _convert_errors(lambda: parse_map_text(text, source).goals)
        if goals is None:
            fail(InvalidGoalsError, source, None, 'no goals (the map has no [CITY_POINTS])')
        return goals
    data = load_yaml(text, source, InvalidGoalsError)
    if not isinstance(data, dict):
        fail(InvalidGoalsError, source, None,
             f"expected a mapping with a 'goals' list, or lines of 'x y', got {short(data)}")
    _check_keys(data, source, InvalidGoalsError)
    if 'goals' not in data:
        fail(InvalidGoalsError, source, None, "missing key 'goals' (a list of [x, y] points)")
    if 'boundary' in data:  # a whole map file: check all of it, not just the goals
        _convert_errors(lambda: parse_map_dict(data, source))
    goals = _parse_goal_list(data['goals'], source, InvalidGoalsError)
    if goals is None:
        fail(InvalidGoalsError, source, 'goals', 'the goal list is empty')
    return goals


def _convert_errors(function: Callable[[], Any]) -> Any:
    """Run ``function``, re-raising an InvalidMapError as InvalidGoalsError (same message)."""
    try:
        return function()
    except InvalidMapError as exc:
        raise InvalidGoalsError(str(exc)) from None


def _parse_goal_lines(text: str, source: str) -> np.ndarray:
    goals = []
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split('#', 1)[0].strip()
        if not content:
            continue
        tokens = _GOAL_SEPARATOR_RE.split(content)
        if len(tokens) != 2 or not all(_NUMBER_RE.fullmatch(token) for token in tokens):
            fail(InvalidGoalsError, source, f'line {number}',
                 f"expected 'x y' or 'x,y', got {short(content)}")
        goals.append(tuple(_number(token, f'line {number}', source, 'a coordinate',
                                   InvalidGoalsError) for token in tokens))
    if not goals:
        fail(InvalidGoalsError, source, None, 'no goals (only comments and blank lines)')
    points = np.asarray(goals, dtype=np.float64)
    _check_magnitude(points, source, InvalidGoalsError, lambda i: f'goal {i}')
    return points


def load_goals(path: str | os.PathLike) -> np.ndarray:
    """
    Load a goals file (see :func:`parse_goals_text`) and return its (n, 2) goals, n >= 1.

    Raises :class:`InvalidGoalsError` whose message starts with the path.
    """
    source, text = read_text(path, InvalidGoalsError)
    return parse_goals_text(text, source)


#: End modes of a robots file entry.
ROBOT_END_MODES = ('closed', 'open', 'fixed')
_ROBOT_KEYS = ('start', 'end_mode', 'end')


class RobotsFile(NamedTuple):
    """The robots of a robots file (see the module docstring)."""

    starts: np.ndarray                # (k, 2)
    end_modes: tuple[str | None, ...]  # None where the entry gives none (the caller's default)
    ends: list[np.ndarray | None]     # the fixed ends, None for the other robots


def parse_robots_dict(data: Any, source: str = '<robots>') -> RobotsFile:
    """
    Return the robots of a parsed robots YAML.

    Raises :class:`InvalidGoalsError` naming the entry.
    """
    error = InvalidGoalsError
    if not isinstance(data, dict) or set(data) != {'robots'}:
        fail(error, source, None, f"expected a mapping with one key 'robots', got "
                                  f'{short(data)}')
    entries = data['robots']
    if not isinstance(entries, list) or not entries:
        fail(error, source, 'robots', f'expected a non-empty list of robots, got '
                                      f'{short(entries)}')
    starts, modes, ends = [], [], []
    for i, entry in enumerate(entries):
        where = f'robots[{i}]'
        if not isinstance(entry, dict):
            fail(error, source, where, f'expected a mapping with a start, got {short(entry)}')
        unknown = [key for key in entry if key not in _ROBOT_KEYS]
        if unknown:
            fail(error, source, where, f'unknown key {short(unknown[0])} (allowed keys: '
                                       f'{", ".join(_ROBOT_KEYS)})')
        if 'start' not in entry:
            fail(error, source, where, 'no start')
        starts.append(_as_points([entry['start']], f'{where}.start', source, error)[0])
        mode = entry.get('end_mode')
        if mode is not None and mode not in ROBOT_END_MODES:
            fail(error, source, f'{where}.end_mode',
                 f'expected one of {", ".join(ROBOT_END_MODES)}, got {short(mode)}')
        if (mode == 'fixed') != ('end' in entry):
            fail(error, source, where, 'end_mode fixed needs an end' if mode == 'fixed'
                 else f'an end needs end_mode fixed, not {mode or "the default"}')
        modes.append(mode)
        ends.append(_as_points([entry['end']], f'{where}.end', source, error)[0]
                    if mode == 'fixed' else None)
    return RobotsFile(starts=np.array(starts), end_modes=tuple(modes), ends=ends)


def load_robots(path: str | os.PathLike) -> RobotsFile:
    """
    Load a robots file (see the module docstring).

    Raises :class:`InvalidGoalsError` whose message starts with the path.
    """
    source, text = read_text(path, InvalidGoalsError)
    return parse_robots_dict(load_yaml(text, source, InvalidGoalsError), source)
