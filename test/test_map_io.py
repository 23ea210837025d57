"""Tests of tsp_mds_planner.io.map_files: map YAML, the CTU text formats and goals files."""

from pathlib import Path
import re

import numpy as np
import pytest
import yaml

from tsp_mds_planner.errors import InvalidGoalsError, InvalidMapError
from tsp_mds_planner.io.map_files import (
    load_goals, load_map, MapFile, parse_goals_text, parse_map_dict)

from conftest import ctu_map

# yaml/ file -> original/ file of the CTU maps folder (see its SOURCES.md).
CTU_PAIRS = {
    'potholes17.yaml': 'potholes-cell.txt',
    'dense53.yaml': 'dense-cell.txt',
    'h2.yaml': 'jf-h2.txt',
    'jh.yaml': 'jf-jh.txt',
    'pb.yaml': 'jf-pb.txt',
    'ta.yaml': 'jf-ta.txt',
    'warehouse.yaml': 'jf-warehouse.txt',
    'complex2.yaml': 'complex2.txt',
    'large.yaml': 'large.txt',
}
# The YAML conversions round coordinates to 6 decimals.
CTU_ATOL = 1e-6

SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]
HOLE_CW = [[1.0, 1.0], [1.0, 2.0], [2.0, 2.0], [2.0, 1.0]]


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_same_map(a: MapFile, b: MapFile, atol: float = 0.0) -> None:
    np.testing.assert_allclose(a.boundary, b.boundary, rtol=0.0, atol=atol)
    assert len(a.obstacles) == len(b.obstacles)
    for ring_a, ring_b in zip(a.obstacles, b.obstacles):
        np.testing.assert_allclose(ring_a, ring_b, rtol=0.0, atol=atol)
    assert (a.goals is None) == (b.goals is None)
    if a.goals is not None:
        np.testing.assert_allclose(a.goals, b.goals, rtol=0.0, atol=atol)


# ---------------------------------------------------------------------------------------------
# Map YAML


def test_yaml_round_trip(tmp_path):
    """A map written with yaml.safe_dump loads back unchanged, orientations untouched."""
    boundary_cw = SQUARE[::-1]
    data = {'frame_id': 'world', 'boundary': boundary_cw, 'obstacles': [HOLE_CW, SQUARE],
            'goals': [[0.5, 0.5], [3.5, 3.0]]}
    path = write(tmp_path, 'm.yaml', yaml.safe_dump(data))
    result = load_map(path)
    assert result.frame_id == 'world'
    assert result.source == str(path)
    assert result.boundary.dtype == np.float64 and result.boundary.shape == (4, 2)
    np.testing.assert_array_equal(result.boundary, boundary_cw)
    assert len(result.obstacles) == 2
    np.testing.assert_array_equal(result.obstacles[0], HOLE_CW)
    np.testing.assert_array_equal(result.obstacles[1], SQUARE)
    np.testing.assert_array_equal(result.goals, [[0.5, 0.5], [3.5, 3.0]])


def test_yaml_defaults(tmp_path):
    """Only the boundary is required: frame 'map', no obstacles, goals None."""
    result = load_map(write(tmp_path, 'm.yaml', 'boundary: [[0, 0], [1, 0], [1, 1]]\n'))
    assert result.frame_id == 'map'
    assert result.obstacles == ()
    assert result.goals is None
    assert result.boundary.dtype == np.float64


def test_yaml_empty_goals_and_obstacles_are_none(tmp_path):
    """`goals: []` and an empty `obstacles:` mean no goals and no obstacles."""
    text = 'boundary: [[0, 0], [1, 0], [1, 1]]\nobstacles:\ngoals: []\n'
    result = load_map(write(tmp_path, 'm.yaml', text))
    assert result.obstacles == ()
    assert result.goals is None


def test_yaml_closing_point_removed():
    """A repeated closing point is dropped from the boundary and the obstacles."""
    data = {'boundary': SQUARE + [SQUARE[0]], 'obstacles': [HOLE_CW + [HOLE_CW[0]], HOLE_CW]}
    result = parse_map_dict(data)
    np.testing.assert_array_equal(result.boundary, SQUARE)
    np.testing.assert_array_equal(result.obstacles[0], HOLE_CW)
    np.testing.assert_array_equal(result.obstacles[1], HOLE_CW)


def test_yaml_nan_and_inf_pass_through(tmp_path):
    """NaN/inf are not checked here (PolygonMap rejects them), nor is the point count."""
    text = 'boundary: [[0, 0], [.nan, 1], [-.inf, 2e400]]\nobstacles: [[[1, 1]]]\n'
    result = load_map(write(tmp_path, 'm.yaml', text))
    assert np.isnan(result.boundary[1, 0])
    assert result.boundary[2, 0] == -np.inf and result.boundary[2, 1] == np.inf
    assert result.obstacles[0].shape == (1, 2)


def test_yaml_exponent_without_dot_is_a_number(tmp_path):
    """`1e-3` is a number (PyYAML alone would read it as a string)."""
    result = load_map(write(tmp_path, 'm.yaml', 'boundary: [[1e-3, 0], [1E2, 0], [1, -2e+1]]\n'))
    np.testing.assert_array_equal(result.boundary, [[1e-3, 0], [100, 0], [1, -20]])


# ---------------------------------------------------------------------------------------------
# CTU text formats


@pytest.mark.parametrize('yaml_name, original', sorted(CTU_PAIRS.items()))
def test_ctu_original_matches_yaml(yaml_name, original):
    """Each CTU original loads to the same rings and goals as its YAML conversion."""
    converted = load_map(ctu_map(f'yaml/{yaml_name}'))
    loaded = load_map(ctu_map(f'original/{original}'))
    assert loaded.frame_id == 'map'
    assert_same_map(loaded, converted, atol=CTU_ATOL)


def test_ctu_goals_of_seed_instances():
    """The indexed format's [CITY_POINTS] become the goals, scaled to metres."""
    potholes = load_map(ctu_map('original/potholes-cell.txt'))
    assert potholes.goals.shape == (17, 2)
    np.testing.assert_allclose(potholes.goals[0], [5.6309664501058, 8.5767948836555])
    assert load_map(ctu_map('original/dense-cell.txt')).goals.shape == (53, 2)
    assert load_map(ctu_map('original/jf-ta.txt')).goals is None


def test_ctu_simple_format_scale(tmp_path):
    """The simple format uses its [SCALE] (default 1.0) and drops a repeated closing point."""
    body = '[BORDER]\n0 0\n10 0\n10 10\n0 10\n0 0\n\n[OBSTACLE]\n2 2\n2 3\n3 3\n'
    unscaled = load_map(write(tmp_path, 'a.txt', body))
    np.testing.assert_array_equal(unscaled.boundary, [[0, 0], [10, 0], [10, 10], [0, 10]])
    np.testing.assert_array_equal(unscaled.obstacles[0], [[2, 2], [2, 3], [3, 3]])
    assert unscaled.goals is None
    scaled = load_map(write(tmp_path, 'b.txt', '[SCALE]\n0.5\n\n' + body))
    np.testing.assert_array_equal(scaled.boundary, unscaled.boundary * 0.5)
    np.testing.assert_array_equal(scaled.obstacles[0], unscaled.obstacles[0] * 0.5)


def test_ctu_indexed_format(tmp_path):
    """Indexed format: ids resolve in any order, unknown sections skipped, centimetres."""
    text = ('[INFO]\nFORMAT=MAP_POINTS\nCOMMENT=a b c\n\n'
            '[MAP_POINTS]\n3 0 400\n0 0 0\n1 400 0\n2 400 400\n'
            '5 100 100\n6 200 100\n7 200 200\n\n'
            '[MAP_BORDER]\n0\n1\n2\n3\n\n[MAP_OBSTACLE]\n7\n6\n5\n7\n\n'
            '[MAP_VISIBILITY_GRAPH]\nPOINT 0\n1 2 3\n\n'
            '[CITY_POINTS]\n0 50 60 0\n1 300 310\n')
    result = load_map(write(tmp_path, 'a.txt', text))
    np.testing.assert_allclose(result.boundary, [[0, 0], [4, 0], [4, 4], [0, 4]])
    np.testing.assert_allclose(result.obstacles[0], [[2, 2], [2, 1], [1, 1]])
    np.testing.assert_allclose(result.goals, [[0.5, 0.6], [3.0, 3.1]])


# ---------------------------------------------------------------------------------------------
# Goals files


@pytest.mark.parametrize('text', [
    '1 2\n3 4\n-5.5 6e1\n',
    '1,2\n3,4\n-5.5,6e1\n',
    '1, 2\n3 , 4\n-5.5,  6e1\n',
    '# goals\n\n1\t2   # first\n   \n3 4#second\n# end\n-5.5 6e1\n',
])
def test_goals_text_variants(tmp_path, text):
    """Text goals accept 'x y', 'x,y' and 'x, y' with comments and blank lines."""
    goals = load_goals(write(tmp_path, 'g.txt', text))
    assert goals.dtype == np.float64
    np.testing.assert_array_equal(goals, [[1, 2], [3, 4], [-5.5, 60]])


def test_goals_yaml(tmp_path):
    """A YAML goals file with a `goals:` list."""
    goals = load_goals(write(tmp_path, 'g.yaml', '# goals\ngoals:\n- [1, 2]\n- [3.5, 4]\n'))
    np.testing.assert_array_equal(goals, [[1, 2], [3.5, 4]])


def test_goals_from_map_files(tmp_path):
    """A map YAML with goals, or a CTU map with [CITY_POINTS], also works as a goals file."""
    data = {'boundary': SQUARE, 'goals': [[1, 1], [2, 3]]}
    goals = load_goals(write(tmp_path, 'm.yaml', yaml.safe_dump(data)))
    np.testing.assert_array_equal(goals, [[1, 1], [2, 3]])
    potholes = load_goals(ctu_map('original/potholes-cell.txt'))
    np.testing.assert_array_equal(
        potholes, load_map(ctu_map('original/potholes-cell.txt')).goals)


def test_parse_goals_text_source():
    """parse_goals_text names its source in errors."""
    np.testing.assert_array_equal(parse_goals_text('1 2'), [[1, 2]])
    with pytest.raises(InvalidGoalsError, match=r'^<goals>: line 2: '):
        parse_goals_text('1 2\nabc')


# ---------------------------------------------------------------------------------------------
# Errors


def check_message(message: str, source: str) -> None:
    assert '\n' not in message
    assert message.startswith(source + ': ')


MAP_ERRORS = [
    ('boundary: [[0, 0], [1, 0], [1, 1]]\nobstacles:\n- [[0, 0], [1, 0], [1, 1]]\n'
     '- [[0, 0], [1, 0], abc]\n',
     r"obstacles\[1\]\[2\]: expected a pair of numbers \[x, y\], got 'abc'"),
    ('boundary: [[0, 0], [1, 0], [1, true]]\n',
     r'boundary\[2\]: expected a pair of numbers \[x, y\], got \[1, True\]'),
    ("boundary: [[0, 0], [1, 0], [1, '1']]\n",
     r"boundary\[2\]: expected a pair of numbers \[x, y\], got \[1, '1'\]"),
    ('boundary: [[0, 0], [1, 0], [1, 1, 1]]\n',
     r'boundary\[2\]: expected a pair of numbers'),
    ('boundary: [0, 0, 1, 0, 1, 1]\n', r'boundary\[0\]: expected a pair of numbers'),
    ('boundary: 5\n', r'boundary: expected a list of \[x, y\] points, got 5'),
    ('boundary: [[0, 0], [1, 0], [1, 1]]\nobstacles: [[0, 0], [1, 0]]\n',
     r'obstacles\[0\]\[0\]: expected a pair of numbers'),
    ('boundary: [[0, 0], [1, 0], [1, 1]]\nobstacles: 3\n', r'obstacles: expected a list of rings'),
    ('boundary: [[0, 0], [1, 0], [1, 1]]\ngoals: [[1, 2], [3]]\n',
     r'goals\[1\]: expected a pair of numbers'),
    ('boundary: [[0, 0], [1, 0], [1, 1]]\nobstacle: []\n',
     r"unknown key 'obstacle' \(allowed keys: frame_id, boundary, obstacles, goals\)"),
    ('obstacles: []\n', r"missing key 'boundary'"),
    ('frame_id: 7\nboundary: [[0, 0], [1, 0], [1, 1]]\n',
     r'frame_id: expected a non-empty string, got 7'),
    ('', r"empty file, expected a mapping with a 'boundary' key"),
    ('- [0, 0]\n', r"expected a mapping with a 'boundary' key at the top level"),
    ('boundary: [[0, 0], [1, 0]\nframe_id: map\n', r'line 2, column \d+: YAML syntax error: '),
    ('boundary: [[0, 0]]\nboundary: [[1, 1]]\n',
     r"line 2, column 1: YAML syntax error: duplicate key 'boundary'"),
    ('[BORDER]\n0 0\n1 0\n1 1\n[OBSTACLE]\n0 0 0\n',
     r"line 6: \[OBSTACLE\]: expected 'x y', got '0 0 0'"),
    ('[BORDER]\n0 0\n1 0\nx 1\n', r"line 4: expected a number in \[BORDER\], got 'x'"),
    ('[BORDER]\n0 0\n[HOLE]\n1 1\n', r'line 3: unknown section \[HOLE\] \(allowed: \[SCALE\]'),
    ('[SCALE]\n0\n[BORDER]\n0 0\n', r'line 1: \[SCALE\]: expected a positive finite factor'),
    ('[SCALE]\n1 2\n[BORDER]\n0 0\n', r'line 1: \[SCALE\]: expected one factor'),
    ('[OBSTACLE]\n0 0\n', r'no \[BORDER\] section'),
    ('[BORDER\n0 0\n', r"line 1: malformed section header '\[BORDER'"),
    ('[MAP_POINTS]\n0 0 0\n1 1 0\n[MAP_BORDER]\n0\n1\n9\n',
     r'line 7: \[MAP_BORDER\]: unknown point id 9 \(not in \[MAP_POINTS\]\)'),
    ('[MAP_POINTS]\n0 0 0\n0 1 0\n', r'line 3: \[MAP_POINTS\]: duplicate point id 0'),
    ('[MAP_POINTS]\n0 0\n', r"line 2: \[MAP_POINTS\]: expected 'id x y', got '0 0'"),
    ('[MAP_POINTS]\n0 0 0\n[MAP_BORDER]\n0 1\n', r'line 4: \[MAP_BORDER\]: expected one point id'),
    ('[MAP_POINTS]\n0 0 0\n', r'no \[MAP_BORDER\] section'),
    ('[MAP_POINTS]\n0 0 0\n[MAP_BORDER]\n0\n[CITY_POINTS]\n0 1\n',
     r"line 6: \[CITY_POINTS\]: expected 'id x y \[reward\]'"),
]


@pytest.mark.parametrize('text, pattern', MAP_ERRORS)
def test_map_errors(tmp_path, text, pattern):
    """Each structural problem raises InvalidMapError with one line: path, location, problem."""
    path = write(tmp_path, 'a.yaml', text)
    with pytest.raises(InvalidMapError, match=re.escape(str(path)) + ': ' + pattern) as info:
        load_map(path)
    check_message(str(info.value), str(path))


def test_map_dict_errors():
    """parse_map_dict checks an already parsed mapping and names its source."""
    with pytest.raises(InvalidMapError, match=r'^<map>: boundary\[1\]: .*got None$'):
        parse_map_dict({'boundary': [[0, 0], None]})
    with pytest.raises(InvalidMapError, match=r'^x.yaml: expected a mapping'):
        parse_map_dict(['boundary'], source='x.yaml')


def test_file_errors(tmp_path):
    """Missing files, folders and binary files give one-line errors, never OSError."""
    missing = tmp_path / 'missing.yaml'
    with pytest.raises(InvalidMapError, match=re.escape(str(missing)) + ': no such file$'):
        load_map(missing)
    with pytest.raises(InvalidGoalsError, match=re.escape(str(missing)) + ': no such file$'):
        load_goals(missing)
    with pytest.raises(InvalidMapError, match=': is a directory'):
        load_map(tmp_path)
    binary = tmp_path / 'b.yaml'
    binary.write_bytes(b'\xff\xfe\x00boundary')
    with pytest.raises(InvalidMapError, match=': not a UTF-8 text file'):
        load_map(binary)


GOALS_ERRORS = [
    ('1 2\n3 4\n\n# c\n5 6\n\n1 2 3\n', r"line 7: expected 'x y' or 'x,y', got '1 2 3'"),
    ('1 2\n3,4,\n', r"line 2: expected 'x y' or 'x,y', got '3,4,'"),
    ('1 2\nthree 4\n', r"line 2: expected 'x y' or 'x,y'"),
    ('', r'no goals \(the file is empty or only comments\)'),
    ('# nothing\n\n', r'no goals'),
    ('goals: []\n', r'goals: the goal list is empty'),
    ('goals:\n', r'goals: the goal list is empty'),
    ('goals: [[1, 2], [x, 3]]\n', r'goals\[1\]: expected a pair of numbers \[x, y\]'),
    ('goal: [[1, 2]]\n', r"unknown key 'goal' \(allowed keys: frame_id, boundary"),
    ('frame_id: map\n', r"missing key 'goals'"),
    ('goals: [[1, 2]\n', r'line 2, column \d+: YAML syntax error: '),
    ('x y\n1 2\n', r"expected a mapping with a 'goals' list, or lines of 'x y'"),
    ('goals: [[1, 2]]\nboundary: 3\n', r'boundary: expected a list of \[x, y\] points'),
    ('[BORDER]\n0 0\n1 0\n1 1\n', r'no goals \(the map has no \[CITY_POINTS\]\)'),
]


@pytest.mark.parametrize('text, pattern', GOALS_ERRORS)
def test_goals_errors(tmp_path, text, pattern):
    """Each problem of a goals file raises InvalidGoalsError with one line naming the place."""
    path = write(tmp_path, 'goals.txt', text)
    with pytest.raises(InvalidGoalsError, match=re.escape(str(path)) + ': ' + pattern) as info:
        load_goals(path)
    check_message(str(info.value), str(path))
