"""MapParams / SolverParams: validation and type conversion."""

import pytest

from tsp_mds_planner import InvalidParameterError, MapParams, SolverParams


def test_parameter_types_are_checked():
    """Parameters refuse lossy or wrong-typed values with the parameter's name."""
    assert MapParams.from_mapping({'embedding_dim': 5.0}).embedding_dim == 5
    assert SolverParams.from_mapping({'snap_tolerance': 1}).snap_tolerance == 1.0
    with pytest.raises(InvalidParameterError, match=r'embedding_dim must be of type int, got 5.5'):
        MapParams.from_mapping({'embedding_dim': 5.5})
    with pytest.raises(InvalidParameterError, match=r'seed must be of type int, got True'):
        SolverParams.from_mapping({'seed': True})
    with pytest.raises(InvalidParameterError, match=r'refine must be of type str, got 3'):
        SolverParams.from_mapping({'refine': 3})


@pytest.mark.parametrize('cls, values, message', [
    (MapParams, {'embedding_dim': 1}, r'embedding_dim must be in \[2, 32\], got 1'),
    (MapParams, {'robot_radius': -1.0}, r'robot_radius must be in \[0, 1000\], got -1.0'),
    (MapParams, {'cdt_min_angle': 40.0}, r'cdt_min_angle must be in \[0, 34\], got 40.0'),
    (SolverParams, {'refine': 'fast'},
     r"refine must be one of none, embedding, geodesic, got 'fast'"),
    (SolverParams, {'refine_kicks': -2}, r'refine_kicks must be in \[-1, 1000000\], got -2'),
    (SolverParams, {'som_gain_decay': 1.0}, r'som_gain_decay must be in \(0, 1\), got 1.0'),
])
def test_out_of_range_values_are_rejected(cls, values, message):
    """Each out-of-range value is rejected with the parameter, its range and the value."""
    with pytest.raises(InvalidParameterError, match=message):
        cls.from_mapping(values)
