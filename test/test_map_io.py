"""Tests of tsp_mds_planner.io.map_files: map YAML, the CTU text formats and goals files."""

from pathlib import Path
import re

from conftest import ctu_map
import numpy as np
import pytest
from tsp_mds_planner.errors import InvalidGoalsError, InvalidMapError
from tsp_mds_planner.io.map_files import (
    load_goals, load_map, MapFile, parse_goals_text, parse_map_dict)
import yaml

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


# ---------------------------------------------------------------------------------------------
# map_server YAML + image

SHARED_REAL = Path(__file__).resolve().parents[1] / '..' / 'shared' / 'maps' / 'real'
REAL_MAPS = ('diag_basement', 'intel_lab', 'nav2_depot', 'nav2_tb3_sandbox', 'nav2_warehouse',
             'tb3_world', 'ubremen')


def _needs_shared_maps() -> Path:
    if not SHARED_REAL.is_dir():
        pytest.skip(f'the shared real maps are not here ({SHARED_REAL.resolve()} is absent)')
    return SHARED_REAL


def _nav2_reference(pixels: np.ndarray, alpha: np.ndarray | None, negate: bool, free: float,
                    occupied: float, mode: str) -> np.ndarray:
    """nav2_map_server's loadMapFromFile, pixel by pixel, for 8-bit RGB(A) pixels."""
    height, width = pixels.shape[:2]
    out = np.zeros((height, width), dtype=np.int8)
    for y in range(height):
        for x in range(width):
            channels = [float(v) * 257.0 for v in pixels[y, x]]
            if mode == 'trinary' and alpha is not None:
                channels.append(float(alpha[y, x]) * 257.0)
            shade = (sum(channels) / len(channels)) / 65535.0
            occ = shade if negate else 1.0 - shade
            if mode == 'trinary':
                cell = 100 if occupied < occ else 0 if occ < free else -1
            elif mode == 'scale':
                if alpha is not None and alpha[y, x] != 255:
                    cell = -1
                elif occupied < occ:
                    cell = 100
                elif occ < free:
                    cell = 0
                else:
                    cell = int(np.rint((occ - free) / (occupied - free) * 100.0))
            else:
                percent = round(shade * 255)
                cell = percent if 0 <= percent <= 100 else -1
            out[height - y - 1, x] = cell  # image row 0 is the top of the map
    return out


def _map_server_yaml(tmp_path: Path, image: str, **fields) -> Path:
    data = {'image': image, 'resolution': 0.1, 'origin': [1.0, -2.0, 0.5], 'negate': 0,
            'occupied_thresh': 0.65, 'free_thresh': 0.196, **fields}
    path = tmp_path / 'map.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('mode', ['trinary', 'scale', 'raw'])
@pytest.mark.parametrize('negate', [0, 1])
@pytest.mark.parametrize('kind', ['L', 'LA', 'RGB', 'RGBA'])
def test_map_server_pixels_follow_nav2_rules(tmp_path, mode, negate, kind):
    """Every pixel becomes the cell nav2_map_server's loader would make of it."""
    from PIL import Image

    from tsp_mds_planner.io.map_server import load_occupancy_grid

    rng = np.random.default_rng(7)
    size = (9, 13)
    channels = {'L': 1, 'LA': 2, 'RGB': 3, 'RGBA': 4}[kind]
    raw = rng.integers(0, 256, (*size, channels), dtype=np.uint8)
    raw[0, :4, :] = [[0], [205], [254], [255]][:4] if channels == 1 else raw[0, :4, :]
    if kind in ('LA', 'RGBA'):
        raw[1, :3, -1] = [255, 0, 128]  # opaque, transparent, half
    image = Image.fromarray(raw[..., 0] if channels == 1 else raw, mode=kind)
    image.save(tmp_path / 'map.png')
    path = _map_server_yaml(tmp_path, 'map.png', mode=mode, negate=negate)
    grid = load_occupancy_grid(path)
    colour = raw[..., :1].repeat(3, axis=2) if kind in ('L', 'LA') else raw[..., :3]
    alpha = raw[..., -1] if kind in ('LA', 'RGBA') else None
    expected = _nav2_reference(colour, alpha, bool(negate), 0.196, 0.65, mode)
    np.testing.assert_array_equal(grid.cells, expected)
    assert grid.cells.dtype == np.int8 and grid.resolution == 0.1
    assert grid.origin == (1.0, -2.0, 0.5) and grid.frame_id == 'map'


def test_map_saver_pgm_golden_values(tmp_path):
    """map_saver's 0/205/254 become occupied/unknown/free; the top image row is the last row."""
    (tmp_path / 'm.pgm').write_bytes(b'P5\n3 2\n255\n' + bytes([0, 205, 254, 254, 254, 254]))
    path = _map_server_yaml(tmp_path, 'm.pgm')
    from tsp_mds_planner.io.map_server import load_occupancy_grid
    np.testing.assert_array_equal(load_occupancy_grid(path).cells, [[0, 0, 0], [100, -1, 0]])
    # free_thresh 0.25 (nav2's depot map) reads 205 as free: occ = 50/255 < 0.25.
    path = _map_server_yaml(tmp_path, 'm.pgm', free_thresh=0.25)
    np.testing.assert_array_equal(load_occupancy_grid(path).cells[1], [100, 0, 0])


def test_map_server_map_gives_the_node_conversion(tmp_path):
    """load_map of a map_server YAML equals grid_to_polygons of its grid (the node's path)."""
    from PIL import Image

    from tsp_mds_planner.io.map_server import load_occupancy_grid
    from tsp_mds_planner.io.occupancy_grid import grid_to_polygons

    pixels = np.full((40, 60), 254, dtype=np.uint8)
    pixels[:, :2] = pixels[:2, :] = pixels[-2:, :] = pixels[:, -2:] = 0
    pixels[10:20, 15:30] = 0
    pixels[25:28, 40:45] = 205
    Image.fromarray(pixels).save(tmp_path / 'rooms.pgm')
    absolute = tmp_path / 'rooms.pgm'
    path = _map_server_yaml(tmp_path, str(absolute))  # an absolute image path works too
    mapfile = load_map(path, min_obstacle_area=0.01)
    grid = load_occupancy_grid(path)
    direct = grid_to_polygons(grid.cells, grid.resolution, grid.origin, min_obstacle_area=0.01)
    np.testing.assert_array_equal(mapfile.boundary, direct.boundary)
    assert len(mapfile.obstacles) == len(direct.obstacles) == 2
    for a, b in zip(mapfile.obstacles, direct.obstacles):
        np.testing.assert_array_equal(a, b)
    assert mapfile.goals is None and mapfile.frame_id == 'map' and mapfile.source == str(path)
    assert mapfile.grid is not None and mapfile.conversion.num_vertices == 12


@pytest.mark.parametrize('fields, match', [
    ({'image': None}, 'image: expected a file name'),
    ({'resolution': 0}, 'resolution: expected a finite number > 0'),
    ({'origin': [0, 0]}, r'origin: expected \[x, y, yaw\]'),
    ({'negate': 2}, 'negate: expected 0 or 1'),
    ({'occupied_thresh': 1.5}, r'occupied_thresh: expected a number in \[0, 1\]'),
    ({'free_thresh': 0.9}, 'free_thresh: 0.9 is above occupied_thresh 0.65'),
    ({'mode': 'fancy'}, 'mode: expected one of trinary, scale, raw'),
    ({'mode': 'scale', 'free_thresh': 0.65}, 'free_thresh: mode scale needs free_thresh below'),
    ({'image': 'absent.pgm'}, 'image: .*absent.pgm: no such file'),
    ({'image': 'notes.txt'}, 'image: .*notes.txt: not an image Pillow can read'),
])
def test_bad_map_server_yaml_is_rejected_with_the_key(tmp_path, fields, match):
    """Each malformed map_server field or image gives one line naming the file and key."""
    (tmp_path / 'm.pgm').write_bytes(b'P5\n1 1\n255\n\xfe')
    (tmp_path / 'notes.txt').write_text('not an image\n')
    path = _map_server_yaml(tmp_path, **{'image': 'm.pgm', **fields})
    with pytest.raises(InvalidMapError, match=f'^{re.escape(str(path))}: {match}'):
        load_map(path)


def test_map_server_yaml_without_a_required_key(tmp_path):
    """A YAML with an image key but no resolution is reported as a map_server YAML."""
    path = write(tmp_path, 'm.yaml', 'image: m.pgm\norigin: [0, 0, 0]\n')
    with pytest.raises(InvalidMapError, match="map_server YAML without 'resolution', 'negate'"):
        load_map(path)


def test_oversized_images_are_refused_before_decoding(tmp_path, monkeypatch):
    """An image with more pixels than the grid limit is refused by its header alone."""
    from tsp_mds_planner.io import map_server

    (tmp_path / 'm.pgm').write_bytes(b'P5\n30 20\n255\n' + bytes(600))
    monkeypatch.setattr(map_server, 'MAX_GRID_CELLS', 599)
    with pytest.raises(InvalidMapError, match='30x20 pixels, more than the limit of 599'):
        load_map(_map_server_yaml(tmp_path, 'm.pgm'))


def test_images_beyond_pillows_own_limit_give_one_error_line(tmp_path, monkeypatch, recwarn):
    """
    Pillow's decompression-bomb warning is not shown: our limit, lower, decides.

    An image Pillow refuses outright is one error naming our limit.
    """
    from PIL import Image

    from tsp_mds_planner.io import map_server

    (tmp_path / 'm.pgm').write_bytes(b'P5\n30 20\n255\n' + bytes([254]) * 600)
    monkeypatch.setattr(Image, 'MAX_IMAGE_PIXELS', 400)  # warns above 400, refuses above 800
    assert load_map(_map_server_yaml(tmp_path, 'm.pgm')).grid.cells.shape == (20, 30)
    assert not [w for w in recwarn if issubclass(w.category, Image.DecompressionBombWarning)]
    monkeypatch.setattr(Image, 'MAX_IMAGE_PIXELS', 250)
    with pytest.raises(InvalidMapError,
                       match=f'm.pgm: more pixels than the limit of {map_server.MAX_GRID_CELLS}$'):
        load_map(_map_server_yaml(tmp_path, 'm.pgm'))


@pytest.mark.parametrize('name', REAL_MAPS)
def test_real_map_server_maps_load_and_build(name):
    """Each shared map_server map converts to a valid PolygonMap with radius 0 and 0.2."""
    from tsp_mds_planner import PolygonMap

    mapfile = load_map(_needs_shared_maps() / f'{name}.yaml', max_map_vertices=10000)
    assert mapfile.goals is None and mapfile.frame_id == 'map'
    assert mapfile.conversion.num_vertices < mapfile.conversion.raw_vertices / 2
    for radius in (0.0, 0.2):
        pmap = PolygonMap.from_rings(mapfile.boundary, mapfile.obstacles, robot_radius=radius)
        assert 3 <= pmap.num_vertices <= 10000


# ---------------------------------------------------------------------------------------------
# Input limits


def test_text_files_larger_than_the_limit_are_refused(tmp_path, monkeypatch):
    """A map or goals file over MAX_TEXT_BYTES is refused by size, without reading it all."""
    from tsp_mds_planner.io import text_files

    monkeypatch.setattr(text_files, 'MAX_TEXT_BYTES', 100)
    path = write(tmp_path, 'm.yaml', 'boundary: [[0, 0], [1, 0], [1, 1]]\n' + '#' * 100)
    with pytest.raises(InvalidMapError, match='larger than the limit of 100 bytes'):
        load_map(path)
    with pytest.raises(InvalidGoalsError, match='larger than the limit of 100 bytes'):
        load_goals(path)


@pytest.mark.parametrize('name, text, match', [
    ('m.yaml', 'boundary: [[0, 0], [1' + '0' * 5000 + ', 0], [1, 1]]\n',
     'line 1, column 21: YAML syntax error: integer with 5001 characters'),
    ('m.txt', '[INFO]\n[MAP_POINTS]\n' + '1' * 5000 + ' 0 0\n', "line 3: .*expected 'id x y'"),
    ('m.txt', '[BORDER]\n0 0\n1' + '0' * 400 + ' 0\n1 1\n', 'line 3: .* overflows a double'),
    ('m.yaml', 'boundary: [[0, 0], [1e200, 0], [1, 1]]\n',
     r'boundary\[1\]: coordinate .* out of range: .* overflow'),
    ('m.txt', '[BORDER]\n0 0\n1e200 0\n1 1\n', r'\[BORDER\] point 1: coordinate .* overflow'),
])
def test_overlong_and_overflowing_numbers_are_named(tmp_path, name, text, match):
    """Huge integers and coordinates that would overflow give a one-line reason, not a crash."""
    with pytest.raises(InvalidMapError, match=match):
        load_map(write(tmp_path, name, text))


def test_overflowing_goal_coordinates_are_named(tmp_path):
    """Goals of 1e200 or a 400-digit number are refused as out of range."""
    with pytest.raises(InvalidGoalsError, match='goal 1: coordinate .* out of range'):
        load_goals(write(tmp_path, 'g.txt', '1 1\n1e200 2\n'))
    with pytest.raises(InvalidGoalsError, match='line 2: coordinate .* overflows a double'):
        load_goals(write(tmp_path, 'g.txt', '1 1\n1' + '0' * 400 + ' 2\n'))
