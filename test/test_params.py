"""The parameter schema: validation, type conversion, and agreement of params.yaml and README."""

from pathlib import Path

import pytest

from tsp_mds_planner import InvalidParameterError, MapParams, SolverParams
from tsp_mds_planner.params import markdown_table, PARAMETER_SETS, ServiceParams, specs

ROOT = Path(__file__).resolve().parents[1]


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
     r"refine must be one of none, embedding, geodesic, sparse, auto, got 'fast'"),
    (SolverParams, {'refine_kicks': -2}, r'refine_kicks must be in \[-1, 1000000\], got -2'),
    (SolverParams, {'som_gain_decay': 1.0}, r'som_gain_decay must be in \(0, 1\), got 1.0'),
])
def test_out_of_range_values_are_rejected(cls, values, message):
    """Each out-of-range value is rejected with the parameter, its range and the value."""
    with pytest.raises(InvalidParameterError, match=message):
        cls.from_mapping(values)


def _params_yaml() -> dict:
    import yaml
    data = yaml.safe_load((ROOT / 'config' / 'params.yaml').read_text())
    return data['/**/tsp_mds_planner']['ros__parameters']


def test_params_yaml_lists_every_parameter_with_its_default():
    """config/params.yaml sets every node parameter (but cache_dir) to the schema's default."""
    listed = _params_yaml()
    expected = {s.name: s.default for cls in PARAMETER_SETS for s in specs(cls)
                if s.name != 'cache_dir'}  # left to $TSP_MDS_PLANNER_CACHE_DIR on purpose
    assert listed == expected


def test_readme_parameter_tables_are_the_schema():
    """Each parameter set's table in the README is the one generated from the schema."""
    readme = (ROOT / 'README.md').read_text()
    for cls in PARAMETER_SETS:
        assert markdown_table(cls) in readme, f'README table of {cls.__name__} differs'


def test_every_schema_range_is_enforced():
    """A value just outside each declared bound is rejected, the bound itself only if closed."""
    for cls in PARAMETER_SETS:
        for spec in specs(cls):
            for bound, is_open, step in ((spec.low, spec.low_open, -1),
                                         (spec.high, spec.high_open, 1)):
                if bound is None:
                    continue
                outside = bound + step * (1 if spec.kind is int else 1e-9 * max(1, abs(bound)))
                with pytest.raises(InvalidParameterError, match=spec.name):
                    cls(**{spec.name: spec.kind(outside)})
                if is_open:
                    with pytest.raises(InvalidParameterError, match=spec.name):
                        cls(**{spec.name: spec.kind(bound)})
                else:
                    assert getattr(cls(**{spec.name: spec.kind(bound)}), spec.name) == bound


def test_empty_string_parameters_accept_none():
    """A string parameter whose off value is empty also takes 'none' (it survives a CLI)."""
    assert ServiceParams(cache_dir='none').cache_dir == ''
    assert ServiceParams(cache_dir='').cache_dir == ''
    assert ServiceParams(cache_dir='/tmp/x').cache_dir == '/tmp/x'
