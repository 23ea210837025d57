"""Reading polygon maps and goal lists from files (ROS-free: numpy, PyYAML; Pillow for images).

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
from typing import Any, Callable, NamedTuple, NoReturn

import numpy as np
import yaml

from ..errors import InvalidGoalsError, InvalidMapError
from ..geometry.rings import open_ring
from .map_server import grid_from_yaml_data, is_map_server_yaml, OccupancyGridMap
from .occupancy_grid import (DEFAULT_FREE_THRESHOLD, DEFAULT_SIMPLIFY_TOLERANCE, grid_to_polygons,
                             GridPolygons)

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

#: Largest map or goals text file read (bytes); the largest published CTU maps are below 2 MB.
MAX_TEXT_BYTES = 64 * 2**20
#: Largest coordinate magnitude accepted (m). Far beyond any map, and small enough that squares
#: and cross products of differences stay finite and exact enough in double precision.
MAX_ABS_COORDINATE = 1e9
#: Longest integer literal read (characters): no map needs more, and Python refuses to convert
#: integers of over 4300 digits.
_MAX_INT_CHARS = 40

_SIMPLE_SECTIONS = ('SCALE', 'BORDER', 'OBSTACLE')
# A section name that only the indexed format has; any of them makes a file indexed.
_INDEXED_MARKERS = frozenset({'INFO', 'MAP_POINTS', 'MAP_BORDER', 'MAP_OBSTACLE', 'CITY_POINTS'})

# Strict number syntax for text formats (float() would also take '1_000' or ' 1').
_NUMBER_RE = re.compile(
    r'[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?)', re.IGNORECASE)
_INT_RE = re.compile(r'[+-]?\d+')
_GOAL_SEPARATOR_RE = re.compile(r'\s*,\s*|\s+')
_SECTION_RE = re.compile(r'\[([A-Za-z0-9_]+)\]')

_MAX_REPR = 60

ErrorType = type[InvalidMapError] | type[InvalidGoalsError]


@dataclass(frozen=True, eq=False)  # eq=False: comparing ndarray fields would raise
class MapFile:
    """The content of a map file, structurally checked but not yet validated geometrically.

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


def _short(value: Any) -> str:
    """Return a one-line, bounded repr of a value for error messages."""
    text = repr(value).replace('\n', ' ')
    return text if len(text) <= _MAX_REPR else text[:_MAX_REPR - 3] + '...'


def _fail(error: ErrorType, source: str, where: str | None, problem: str) -> NoReturn:
    """Raise ``error`` with the one-line message ``source: where: problem``."""
    parts = [source] + ([where] if where else []) + [problem]
    raise error(': '.join(parts).replace('\n', ' '))


def _is_number(value: Any) -> bool:
    # bool is an int subclass, but `true` as a coordinate is surely a mistake.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_points(value: Any, where: str, source: str, error: ErrorType) -> np.ndarray:
    """Convert a YAML list of [x, y] pairs to an (k, 2) float64 array."""
    if not isinstance(value, (list, tuple)):
        _fail(error, source, where, f'expected a list of [x, y] points, got {_short(value)}')
    points = np.empty((len(value), 2), dtype=np.float64)
    for i, point in enumerate(value):
        if not (isinstance(point, (list, tuple)) and len(point) == 2
                and all(_is_number(c) for c in point)):
            _fail(error, source, f'{where}[{i}]',
                  f'expected a pair of numbers [x, y], got {_short(point)}')
        try:
            points[i] = (float(point[0]), float(point[1]))
        except OverflowError:  # a YAML integer too large for a float
            _fail(error, source, f'{where}[{i}]', f'coordinate out of range: {_short(point)}')
    _check_magnitude(points, source, error, lambda i: f'{where}[{i}]')
    return points


def _check_magnitude(points: np.ndarray, source: str, error: ErrorType,
                     where: Callable[[int], str]) -> None:
    """Refuse finite coordinates so large that the geometry would overflow."""
    with np.errstate(invalid='ignore'):
        huge = np.isfinite(points) & (np.abs(points) > MAX_ABS_COORDINATE)
    if huge.any():
        i = int(np.nonzero(huge.any(axis=1))[0][0])
        _fail(error, source, where(i),
              f'coordinate {_short(points[i].tolist())} out of range: |x|, |y| must be at most '
              f'{MAX_ABS_COORDINATE:g} m (larger values overflow the geometry)')


def _read_text(path: str | os.PathLike, error: ErrorType) -> tuple[str, str]:
    """Read a UTF-8 text file; return (source, text) or raise ``error`` with a clear reason."""
    source = os.fspath(path)
    if isinstance(source, bytes):
        source = os.fsdecode(source)
    try:
        with open(source, 'rb') as stream:
            raw = stream.read(MAX_TEXT_BYTES + 1)  # bounded: the path may be a device or pipe
    except FileNotFoundError:
        _fail(error, source, None, 'no such file')
    except IsADirectoryError:
        _fail(error, source, None, 'is a directory, not a file')
    except PermissionError:
        _fail(error, source, None, 'permission denied')
    except OSError as exc:
        _fail(error, source, None, f'cannot read: {exc.strerror or exc}')
    if len(raw) > MAX_TEXT_BYTES:
        _fail(error, source, None, f'larger than the limit of {MAX_TEXT_BYTES} bytes')
    try:
        text = raw.decode('utf-8-sig')  # -sig: tolerate a byte order mark
    except UnicodeDecodeError as exc:
        _fail(error, source, None, f'not a UTF-8 text file (byte {exc.start})')
    return source, text


def _first_content_line(text: str) -> str:
    """Return the first line that is neither blank nor a whole-line ``#`` comment."""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped and not stripped.startswith('#'):
            return stripped
    return ''


# --------------------------------------------------------------------------------------------
# YAML


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate mapping keys (PyYAML silently keeps the last one)."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            seen: set = set()
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:  # unhashable key: the base class reports it
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        None, None, f'duplicate key {_short(key)}', key_node.start_mark)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.Node) -> int:
        """Refuse overlong integers with their position (int() would raise without one)."""
        text = self.construct_scalar(node)
        if len(text) > _MAX_INT_CHARS:
            raise yaml.constructor.ConstructorError(
                None, None, f'integer with {len(text)} characters (at most {_MAX_INT_CHARS})',
                node.start_mark)
        return super().construct_yaml_int(node)


_StrictLoader.add_constructor('tag:yaml.org,2002:int', _StrictLoader.construct_yaml_int)


# PyYAML follows YAML 1.1, where `1e-3` (no dot) is a string; YAML 1.2 and users read it as a
# number, so resolve it as a float.
_StrictLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def _load_yaml(text: str, source: str, error: ErrorType) -> Any:
    """Parse YAML text; syntax errors become one-line ``error`` messages with a line number."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f'line {mark.line + 1}, column {mark.column + 1}' if mark else None
        problem = exc.problem or exc.context or 'invalid YAML'
        _fail(error, source, where, f'YAML syntax error: {problem}')
    except yaml.YAMLError as exc:
        _fail(error, source, None, f'YAML syntax error: {exc}')
    except RecursionError:
        _fail(error, source, None, 'YAML syntax error: nesting too deep')


def _check_keys(data: Any, source: str, error: ErrorType) -> None:
    """Require a mapping whose keys are all map keys (a typo must not be silently ignored)."""
    if data is None:
        _fail(error, source, None, "empty file, expected a mapping with a 'boundary' key")
    if not isinstance(data, dict):
        _fail(error, source, None,
              f"expected a mapping with a 'boundary' key at the top level, got {_short(data)}")
    unknown = [key for key in data if key not in MAP_KEYS]
    if unknown:
        _fail(error, source, None,
              f'unknown key {_short(unknown[0])} (allowed keys: {", ".join(MAP_KEYS)})')


def _parse_goal_list(value: Any, source: str, error: ErrorType) -> np.ndarray | None:
    """Parse the value of a ``goals`` key; None or an empty list means no goals."""
    if value is None:
        return None
    goals = _as_points(value, 'goals', source, error)
    return goals if len(goals) else None


def parse_map_dict(data: Any, source: str = '<map>') -> MapFile:
    """Build a :class:`MapFile` from parsed map YAML (see the module docstring for the keys).

    Raises :class:`InvalidMapError` naming ``source`` and the offending key or point.
    """
    _check_keys(data, source, InvalidMapError)
    frame_id = data.get('frame_id', 'map')
    if not isinstance(frame_id, str) or not frame_id.strip():
        _fail(InvalidMapError, source, 'frame_id',
              f'expected a non-empty string, got {_short(frame_id)}')
    if data.get('boundary') is None:
        _fail(InvalidMapError, source, None, "missing key 'boundary' (a list of [x, y] points)")
    boundary = open_ring(
        _as_points(data['boundary'], 'boundary', source, InvalidMapError))
    raw_obstacles = data.get('obstacles')
    if raw_obstacles is None:  # `obstacles:` with nothing after it
        raw_obstacles = []
    if not isinstance(raw_obstacles, (list, tuple)):
        _fail(InvalidMapError, source, 'obstacles',
              f'expected a list of rings (lists of [x, y] points), got {_short(raw_obstacles)}')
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
                _fail(InvalidMapError, source, f'line {number}',
                      f'malformed section header {_short(stripped)}')
            sections.append(_Section(match.group(1).upper(), number, []))
        elif not sections:
            _fail(InvalidMapError, source, f'line {number}',
                  f'data before the first [SECTION] header: {_short(stripped)}')
        else:
            sections[-1].rows.append((number, stripped.split()))
    return sections


def _number(token: str, where: str, source: str, what: str,
            error: ErrorType = InvalidMapError) -> float:
    if not _NUMBER_RE.fullmatch(token):
        _fail(error, source, where, f'expected {what}, got {_short(token)}')
    value = float(token)
    if math.isinf(value) and 'inf' not in token.lower():
        _fail(error, source, where, f'{what[2:] if what.startswith("a ") else what} '
                                    f'{_short(token)} overflows a double')
    return value


def _is_id(token: str) -> bool:
    """A CTU point id: an integer literal of reasonable length."""
    return len(token) <= _MAX_INT_CHARS and _INT_RE.fullmatch(token) is not None


def _xy_rows(section: _Section, source: str, allowed: tuple[int, ...],
             expected: str) -> list[tuple[int, list[float]]]:
    """Parse rows of numbers with one of the ``allowed`` column counts."""
    out = []
    for number, tokens in section.rows:
        where = f'line {number}'
        if len(tokens) not in allowed:
            _fail(InvalidMapError, source, where,
                  f'[{section.name}]: expected {expected!r}, got {_short(" ".join(tokens))}')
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
            _fail(InvalidMapError, source, where,
                  f'unknown section [{section.name}] (allowed: '
                  + ', '.join(f'[{name}]' for name in _SIMPLE_SECTIONS) + ')')
        if section.name == 'SCALE':
            if seen_scale:
                _fail(InvalidMapError, source, where, 'more than one [SCALE] section')
            seen_scale = True
            tokens = [token for _, row in section.rows for token in row]
            if len(tokens) != 1:
                _fail(InvalidMapError, source, where,
                      f'[SCALE]: expected one factor, got {_short(" ".join(tokens))}')
            scale = _number(tokens[0], where, source, 'a number in [SCALE]')
            # The scale is how the loader reads every coordinate, so check it here.
            if not (math.isfinite(scale) and scale > 0.0):
                _fail(InvalidMapError, source, where,
                      f'[SCALE]: expected a positive finite factor, got {tokens[0]!r}')
            continue
        rows = [values for _, values in _xy_rows(section, source, (2,), 'x y')]
        if section.name == 'BORDER':
            if boundary is not None:
                _fail(InvalidMapError, source, where, 'more than one [BORDER] section')
            boundary = rows
        else:
            obstacles.append(rows)
    if boundary is None:
        _fail(InvalidMapError, source, None, 'no [BORDER] section')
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
                _fail(InvalidMapError, source, where, f'more than one [{section.name}] section')
            seen.add(section.name)
        if section.name == 'MAP_POINTS':
            for number, tokens in section.rows:
                if len(tokens) != 3 or not _is_id(tokens[0]):
                    _fail(InvalidMapError, source, f'line {number}',
                          f"[MAP_POINTS]: expected 'id x y', got {_short(' '.join(tokens))}")
                point_id = int(tokens[0])
                if point_id in points:
                    _fail(InvalidMapError, source, f'line {number}',
                          f'[MAP_POINTS]: duplicate point id {point_id}')
                points[point_id] = (
                    _number(tokens[1], f'line {number}', source, 'a number in [MAP_POINTS]'),
                    _number(tokens[2], f'line {number}', source, 'a number in [MAP_POINTS]'))
        elif section.name in ('MAP_BORDER', 'MAP_OBSTACLE'):
            ids = []
            for number, tokens in section.rows:
                if len(tokens) != 1 or not _is_id(tokens[0]):
                    _fail(InvalidMapError, source, f'line {number}',
                          f'[{section.name}]: expected one point id, '
                          f'got {_short(" ".join(tokens))}')
                ids.append((number, int(tokens[0])))
            rings.append((section, ids))
        elif section.name == 'CITY_POINTS':
            rows = _xy_rows(section, source, (3, 4), 'id x y [reward]')
            goals = [values[1:3] for _, values in rows]
        # Every other section ([INFO], convex regions, visibility graphs, meshes) is skipped.
    if 'MAP_BORDER' not in seen:
        _fail(InvalidMapError, source, None, 'no [MAP_BORDER] section')

    def resolve(section: _Section, ids: list[tuple[int, int]]) -> np.ndarray:
        rows = []
        for number, point_id in ids:
            if point_id not in points:
                _fail(InvalidMapError, source, f'line {number}',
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
    """Parse the text of a map file: CTU text format if it starts with ``[``, YAML otherwise.

    Raises :class:`InvalidMapError` naming ``source`` and the offending line, key or point.
    """
    if _first_content_line(text).startswith('['):
        sections = _split_sections(text, source)
        names = {section.name for section in sections}
        if names & _INDEXED_MARKERS:
            return _parse_indexed(sections, source)
        return _parse_simple(sections, source)
    return parse_map_dict(_load_yaml(text, source, InvalidMapError), source)


def load_map(path: str | os.PathLike, *, free_threshold: int = DEFAULT_FREE_THRESHOLD,
             min_obstacle_area: float = 0.0,
             simplify_tolerance: float = DEFAULT_SIMPLIFY_TOLERANCE,
             max_map_vertices: int | None = None,
             cancelled: Callable[[], bool] | None = None) -> MapFile:
    """Load a map file (map YAML, map_server YAML or a CTU text format, detected by content).

    CTU indexed-format coordinates are multiplied by :data:`INDEXED_FORMAT_SCALE` (0.01, the
    published maps are in centimetres); the simple format uses its ``[SCALE]`` (default 1.0).

    The keyword arguments apply to map_server maps only and are passed to
    :func:`~tsp_mds_planner.io.occupancy_grid.grid_to_polygons` (see there); the other formats
    ignore them. Raises :class:`InvalidMapError` whose message starts with the path.
    """
    source, text = _read_text(path, InvalidMapError)
    if _first_content_line(text).startswith('['):
        return parse_map_text(text, source)
    data = _load_yaml(text, source, InvalidMapError)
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
    """Parse a goals file's text: YAML with a ``goals:`` list, a CTU map, or ``x y`` lines.

    Text lines hold ``x y``, ``x,y`` or ``x, y``; ``#`` comments and blank lines are ignored.
    Returns an (n, 2) float64 array with n >= 1; raises :class:`InvalidGoalsError`.
    """
    first = _first_content_line(text)
    if not first:
        _fail(InvalidGoalsError, source, None, 'no goals (the file is empty or only comments)')
    first_token = _GOAL_SEPARATOR_RE.split(first.split('#', 1)[0].strip(), maxsplit=1)[0]
    if _NUMBER_RE.fullmatch(first_token):
        return _parse_goal_lines(text, source)
    if first.startswith('['):
        goals = _convert_errors(lambda: parse_map_text(text, source).goals)
        if goals is None:
            _fail(InvalidGoalsError, source, None, 'no goals (the map has no [CITY_POINTS])')
        return goals
    data = _load_yaml(text, source, InvalidGoalsError)
    if not isinstance(data, dict):
        _fail(InvalidGoalsError, source, None,
              f"expected a mapping with a 'goals' list, or lines of 'x y', got {_short(data)}")
    _check_keys(data, source, InvalidGoalsError)
    if 'goals' not in data:
        _fail(InvalidGoalsError, source, None, "missing key 'goals' (a list of [x, y] points)")
    if 'boundary' in data:  # a whole map file: check all of it, not just the goals
        _convert_errors(lambda: parse_map_dict(data, source))
    goals = _parse_goal_list(data['goals'], source, InvalidGoalsError)
    if goals is None:
        _fail(InvalidGoalsError, source, 'goals', 'the goal list is empty')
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
            _fail(InvalidGoalsError, source, f'line {number}',
                  f"expected 'x y' or 'x,y', got {_short(content)}")
        goals.append(tuple(_number(token, f'line {number}', source, 'a coordinate',
                                   InvalidGoalsError) for token in tokens))
    if not goals:
        _fail(InvalidGoalsError, source, None, 'no goals (only comments and blank lines)')
    points = np.asarray(goals, dtype=np.float64)
    _check_magnitude(points, source, InvalidGoalsError, lambda i: f'goal {i}')
    return points


def load_goals(path: str | os.PathLike) -> np.ndarray:
    """Load a goals file (see :func:`parse_goals_text`) and return its (n, 2) goals, n >= 1.

    Raises :class:`InvalidGoalsError` whose message starts with the path.
    """
    source, text = _read_text(path, InvalidGoalsError)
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
    """The robots of a parsed robots YAML; raises :class:`InvalidGoalsError` naming the entry."""
    error = InvalidGoalsError
    if not isinstance(data, dict) or set(data) != {'robots'}:
        _fail(error, source, None, f"expected a mapping with one key 'robots', got "
                                   f'{_short(data)}')
    entries = data['robots']
    if not isinstance(entries, list) or not entries:
        _fail(error, source, 'robots', f'expected a non-empty list of robots, got '
                                       f'{_short(entries)}')
    starts, modes, ends = [], [], []
    for i, entry in enumerate(entries):
        where = f'robots[{i}]'
        if not isinstance(entry, dict):
            _fail(error, source, where, f'expected a mapping with a start, got {_short(entry)}')
        unknown = [key for key in entry if key not in _ROBOT_KEYS]
        if unknown:
            _fail(error, source, where, f'unknown key {_short(unknown[0])} (allowed keys: '
                                        f'{", ".join(_ROBOT_KEYS)})')
        if 'start' not in entry:
            _fail(error, source, where, 'no start')
        starts.append(_as_points([entry['start']], f'{where}.start', source, error)[0])
        mode = entry.get('end_mode')
        if mode is not None and mode not in ROBOT_END_MODES:
            _fail(error, source, f'{where}.end_mode',
                  f'expected one of {", ".join(ROBOT_END_MODES)}, got {_short(mode)}')
        if (mode == 'fixed') != ('end' in entry):
            _fail(error, source, where, 'end_mode fixed needs an end' if mode == 'fixed'
                  else f'an end needs end_mode fixed, not {mode or "the default"}')
        modes.append(mode)
        ends.append(_as_points([entry['end']], f'{where}.end', source, error)[0]
                    if mode == 'fixed' else None)
    return RobotsFile(starts=np.array(starts), end_modes=tuple(modes), ends=ends)


def load_robots(path: str | os.PathLike) -> RobotsFile:
    """Load a robots file (see the module docstring); raises :class:`InvalidGoalsError` whose
    message starts with the path."""
    source, text = _read_text(path, InvalidGoalsError)
    return parse_robots_dict(_load_yaml(text, source, InvalidGoalsError), source)
