"""PolygonMap: validation messages, repair (merge, clip, inflate), components, goal checks."""

from conftest import SQUARE
import numpy as np
import pytest
from tsp_mds_planner import InvalidGoalsError, InvalidMapError, PolygonMap, UnreachableGoalError


@pytest.mark.parametrize('boundary, obstacles, message', [
    ([[0, 0], [1, 0]], [], r'^boundary: fewer than 3 distinct points$'),
    ([[0, 0], [1, 0], [1, 0], [0, 0]], [], r'^boundary: fewer than 3 distinct points$'),
    ([[0, 0], [1, float('nan')], [1, 1]], [], r'^boundary: point 1 is not finite'),
    ([[0, 0], [float('inf'), 0], [1, 1]], [], r'^boundary: point 1 is not finite'),
    ([[0, 0], [2, 2], [2, 0], [0, 2]], [], r'^boundary: ring is self-intersecting$'),
    (SQUARE, [[[1, 1], [2, 1]]], r'^obstacle 0: fewer than 3 distinct points$'),
    (SQUARE, [[[1, 1], [2, 1], [2, 2]], [[3, 3], [5, 5], [5, 3], [3, 5]]],
     r'^obstacle 1: ring is self-intersecting$'),
    (SQUARE, [[[-1, -1], [11, -1], [11, 11], [-1, 11]]], r'^free space is empty$'),
    ([[0, 0], [1, 0], [2, 0]], [], r'^boundary: ring has zero area \(all points collinear\)$'),
    ([[0, 0], [1], [1, 1]], [], r'^boundary: points must be'),
])
def test_rejections(boundary, obstacles, message):
    """Each invalid map is rejected with a message naming the ring and the problem."""
    with pytest.raises(InvalidMapError, match=message):
        PolygonMap.from_rings(boundary, obstacles)


def test_too_many_vertices():
    """A map with more free-space vertices than max_map_vertices is rejected."""
    with pytest.raises(InvalidMapError, match=r'map has 4 free-space vertices, more than '
                                              r'max_map_vertices=3'):
        PolygonMap.from_rings(SQUARE, max_map_vertices=3)


def test_empty_after_inflation():
    """Inflating by a radius that closes the free space says so."""
    with pytest.raises(InvalidMapError, match='free space is empty after inflating'):
        PolygonMap.from_rings(SQUARE, robot_radius=6.0)


def test_overlapping_obstacles_merge_and_crossing_is_clipped():
    """Overlapping obstacles become one hole; an obstacle crossing the boundary is clipped."""
    m = PolygonMap.from_rings(SQUARE, [[[2, 2], [4, 2], [4, 4], [2, 4]],
                                       [[3, 3], [5, 3], [5, 5], [3, 5]],
                                       [[8, 4], [12, 4], [12, 6], [8, 6]]])
    assert m.num_obstacles == 1
    assert len(m.components) == 1
    assert m.free_space.area == pytest.approx(100 - 7 - 4)
    assert m.free_space.exterior.coords[0] is not None
    # The clipped obstacle notches the boundary: 4 + 4 extra boundary vertices.
    assert len(m.rings[0]) == 8


def test_orientation_and_reflex_vertices(l_corridor):
    """Rings keep free space on the left; the L-corridor has exactly one reflex corner."""
    assert l_corridor.is_reflex.sum() == 1
    assert l_corridor.vertices[l_corridor.is_reflex][0].tolist() == [4.0, 4.0]
    m = PolygonMap.from_rings(list(reversed(SQUARE)), [[[4, 4], [6, 4], [6, 6], [4, 6]]])
    assert m.is_reflex.sum() == 4  # the hole's corners, whatever the input orientation
    assert set(map(tuple, m.vertices[m.is_reflex])) == {(4, 4), (6, 4), (6, 6), (4, 6)}


def test_components_and_unreachable_goals():
    """A wall across the map makes two components; goals on both sides are rejected."""
    m = PolygonMap.from_rings(SQUARE, [[[-1, 4], [11, 4], [11, 6], [-1, 6]]])
    assert len(m.components) == 2
    m.validate_goals([[1, 1], [9, 2]])
    with pytest.raises(UnreachableGoalError, match=r'goals \[1\] are not reachable from goal 0'):
        m.validate_goals([[1, 1], [1, 9], [2, 2]])


def test_goal_rejections(two_rooms):
    """Outside, NaN, empty and too many goals are rejected naming the goal indices."""
    with pytest.raises(InvalidGoalsError, match=r'goals \[1, 3\] are outside the free space'):
        two_rooms.validate_goals([[1, 1], [5, 1], [2, 2], [20, 20]])
    with pytest.raises(InvalidGoalsError, match=r'goals \[0\] are not finite'):
        two_rooms.validate_goals([[np.nan, 1]])
    with pytest.raises(InvalidGoalsError, match='no goals given'):
        two_rooms.validate_goals([])
    with pytest.raises(InvalidGoalsError, match='3 goals, more than max_goals=2'):
        two_rooms.validate_goals([[1, 1]] * 3, max_goals=2)


def test_snap_tolerance(square_map):
    """Goals just outside are snapped inside within snap_tolerance, rejected beyond it."""
    pts, _, _ = square_map.validate_goals([[5, 5], [10.05, 5]], snap_tolerance=0.1)
    assert 9.99 < pts[1, 0] < 10.0 and pts[1, 1] == 5
    assert square_map.component_of(pts).tolist() == [0, 0]
    with pytest.raises(InvalidGoalsError, match=r'goals \[1\] are outside the free space '
                                                r'\(beyond snap_tolerance=0.01\)'):
        square_map.validate_goals([[5, 5], [10.05, 5]], snap_tolerance=0.01)


def test_goals_on_boundary_are_free(square_map):
    """Goals on the boundary and on vertices are in the (closed) free space."""
    pts, comp, _ = square_map.validate_goals([[0, 0], [5, 0], [10, 10]])
    assert comp == 0 and len(pts) == 3


@pytest.mark.parametrize('boundary, message', [
    ([[0, 0], [1e30, 0], [1e30, 1e30], [0, 1e30]],
     r'^boundary: point 1 \(1e\+30, 0\) is out of range: \|x\|, \|y\| must be at most 1e\+09 m$'),
    ([[0, 0], [1e-4, 0], [1e-4, 1e-4], [0, 1e-4]],
     r'^boundary: the map is 0.0001 m across, less than 0.001 m$'),
    ([[1e8, 0], [1e8 + 10, 0], [1e8 + 10, 10], [1e8, 10]],
     r'^boundary: the map is 10 m across but reaches 1e\+08 m from the origin, more than '
     r'1e\+06 times its size \(beyond the precision of the geometry\): move its origin closer$'),
])
def test_coordinate_limits(boundary, message):
    """
    Coordinates or maps beyond the limits are refused with the limit in the message.

    The limits: coordinates beyond 1e9 m, a map under a millimetre, or one farther from the origin
    than 1e6 times its size.
    """
    with pytest.raises(InvalidMapError, match=message):
        PolygonMap.from_rings(boundary)


def test_an_obstacle_beyond_the_limits_is_named():
    """An obstacle ring out of range is refused naming the obstacle and the point."""
    with pytest.raises(InvalidMapError, match=r'^obstacle 1: point 2 \(5, 1e\+12\) is out of'):
        PolygonMap.from_rings(SQUARE, [[[1, 1], [2, 1], [2, 2]], [[5, 5], [6, 5], [5, 1e12]]])


def test_a_map_at_the_magnitude_limit_plans():
    """
    A 2e9 m square (coordinates +-1e9 m, the limit) with an obstacle precomputes and plans.

    Its tour's length scales with the map.
    """
    from tsp_mds_planner import TourPlanner

    s = 1e9
    box = np.array([[-s, -s], [s, -s], [s, s], [-s, s]])
    planner = TourPlanner.from_rings(box, [box * 0.1 + [0.3 * s, 0]])
    goals = np.array([[-0.5, 0.1], [0.9, 0.1], [0.5, 0.5], [0.3, -0.5], [0.0, 0.0]]) * s
    tour = planner.plan(goals)
    small = TourPlanner.from_rings(box / s, [box / s * 0.1 + [0.3, 0]]).plan(goals / s)
    assert tour.length == pytest.approx(small.length * s, rel=1e-9)


def test_vectorized_ring_checks_equal_the_one_by_one_checks():
    """
    All rings checked at once give the arrays (and the errors) of the checks ring by ring.

    Closing points and repeated points dropped, a collinear ring refused by name.
    """
    from tsp_mds_planner.geometry.polygon_map import _ring_array, _ring_arrays

    rng = np.random.default_rng(3)
    rings = []
    for k in range(40):
        ring = rng.uniform(0, 10, (int(rng.integers(3, 9)), 2)).round(1)
        if k % 3 == 0:
            ring = np.vstack([ring, ring[:1]])  # closed
        if k % 4 == 0:
            ring = np.insert(ring, 1, ring[1], axis=0)  # a repeated point
        rings.append(ring)
    names = [f'obstacle {k}' for k in range(len(rings))]
    for got, ring, name in zip(_ring_arrays(rings, names), rings, names):
        np.testing.assert_array_equal(got, _ring_array(ring, name))
    rings[7] = np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]])
    with pytest.raises(InvalidMapError, match=r'^obstacle 7: ring has zero area'):
        _ring_arrays(rings, names)
