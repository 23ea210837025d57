"""Persistent precompute cache: round trip, keys, corrupt/foreign files, atomic writes."""

from __future__ import annotations

import dataclasses
import os

from conftest import random_free_points, random_map
import numpy as np
import pytest
from tsp_mds_planner import cache as precompute_cache
from tsp_mds_planner import MapParams, PolygonMap, SolverParams, TourPlanner
from tsp_mds_planner.cache import cache_key, PrecomputeCache


@pytest.fixture(scope='module')
def planner() -> TourPlanner:
    """Return a precompute of a small random map with holes."""
    boundary, obstacles = random_map(5, holes=4)
    return TourPlanner.precompute(PolygonMap.from_rings(boundary, obstacles),
                                  MapParams(embedding_dim=4))


def _same_map(planner: TourPlanner) -> PolygonMap:
    m = planner.map
    return PolygonMap.from_rings(m.input_boundary, m.input_obstacles)


class Warnings(list):
    """Collects the cache's warning lines."""

    def __call__(self, message: str) -> None:
        self.append(message)


def test_round_trip_plans_the_same_tours(planner, tmp_path):
    """A loaded precompute has equal arrays and plans exactly the same tour."""
    cache = PrecomputeCache(tmp_path / 'cache')
    path = cache.save(planner)
    assert path is not None and path.parent == tmp_path / 'cache'
    loaded = cache.load(_same_map(planner), planner.params)
    assert loaded is not None and set(loaded.timings) == {'cache_load'}
    for a, b in zip(loaded.metric.table, planner.metric.table):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(loaded.vertex_coords, planner.vertex_coords)
    np.testing.assert_array_equal(loaded.triangulation.triangles,
                                  planner.triangulation.triangles)
    assert loaded.stress == planner.stress
    goals = random_free_points(planner.map, 30, seed=2)
    for refine in ('none', 'geodesic'):
        a = planner.plan(goals, SolverParams(refine=refine))
        b = loaded.plan(goals, SolverParams(refine=refine))
        np.testing.assert_array_equal(a.order, b.order)
        assert a.length == b.length
        np.testing.assert_array_equal(a.path, b.path)


def test_key_depends_on_every_map_parameter_and_the_map(planner):
    """Changing any MapParams field, or the map, changes the key."""
    pmap, base = planner.map, planner.params
    keys = {cache_key(pmap, base)}
    changed = {'robot_radius': 0.1, 'max_map_vertices': 4999, 'max_precompute_memory': 100,
               'embedding_dim': 5,
               'mds_max_iter': 299, 'mds_tolerance': 2e-5, 'mds_weight_exponent': 1.0,
               'mds_method': 'smacof', 'mds_pivots': 100, 'mds_seed': 1,
               'min_component_area': 0.5,
               'cdt_max_area': 1.0, 'cdt_min_angle': 20.0}
    assert set(changed) == {f.name for f in dataclasses.fields(MapParams)}, \
        'a new MapParams field: add it here'
    for name, value in changed.items():
        key = cache_key(pmap, dataclasses.replace(base, **{name: value}))
        if name in precompute_cache.UNKEYED_PARAMS:
            assert key == cache_key(pmap, base), f'{name} must not change the key'
        keys.add(key)
    moved = [o + 0.01 for o in pmap.input_obstacles]
    keys.add(cache_key(PolygonMap.from_rings(pmap.input_boundary, moved), base))
    assert len(keys) == len(changed) - len(precompute_cache.UNKEYED_PARAMS) + 2
    assert cache_key(_same_map(planner), base) == cache_key(pmap, base)


def test_missing_entry_or_other_parameters_is_a_silent_miss(planner, tmp_path):
    """No file for the key: None without a warning."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    assert cache.load(planner.map, planner.params) is None
    cache.save(planner)
    other = dataclasses.replace(planner.params, embedding_dim=5)
    assert cache.load(planner.map, other) is None
    assert warnings == []


@pytest.mark.parametrize('content', [b'', b'not a zip file at all', b'PK\x03\x04garbage'])
def test_corrupt_file_is_ignored_with_a_warning_then_rebuilt(planner, tmp_path, content):
    """A corrupt entry gives a warning and a miss; saving again replaces it."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    path = cache.path(planner.map, planner.params)
    path.write_bytes(content)
    assert cache.load(planner.map, planner.params) is None
    assert len(warnings) == 1 and str(path) in warnings[0] and 'recomputing' in warnings[0]
    cache.save(planner)
    assert cache.load(planner.map, planner.params) is not None


def test_truncated_file_is_ignored(planner, tmp_path):
    """A half-written entry (cut in the middle) is a warning and a miss."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    path = cache.save(planner)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    assert cache.load(planner.map, planner.params) is None and len(warnings) == 1


def test_foreign_file_under_the_key_is_ignored(planner, tmp_path):
    """An entry of another map copied under this map's name is detected and ignored."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    other = TourPlanner.precompute(PolygonMap.from_rings([[0, 0], [4, 0], [4, 4], [0, 4]]),
                                   planner.params)
    os.replace(cache.save(other), cache.path(planner.map, planner.params))
    assert cache.load(planner.map, planner.params) is None
    assert 'another map' in warnings[0]


def test_other_format_version_is_ignored(planner, tmp_path, monkeypatch):
    """A file written by another format version is not used."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    path = cache.save(planner)
    monkeypatch.setattr(precompute_cache, 'FORMAT_VERSION', precompute_cache.FORMAT_VERSION + 1)
    os.replace(path, cache.path(planner.map, planner.params))  # the new version's name
    assert cache.load(planner.map, planner.params) is None
    assert 'format version' in warnings[0]


def test_failed_write_leaves_no_partial_file(planner, tmp_path, monkeypatch):
    """A write that fails midway leaves the old entry and no temporary file."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    path = cache.save(planner)
    before = path.read_bytes()

    def broken(out, **arrays):
        out.write(b'partial')
        raise OSError('disk full')

    monkeypatch.setattr(precompute_cache.np, 'savez', broken)
    assert cache.save(planner) is None
    assert 'disk full' in warnings[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    assert path.read_bytes() == before


def test_unusable_directory_is_a_warning_not_an_error(planner, tmp_path):
    """A cache directory that cannot be created only warns."""
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    warnings = Warnings()
    cache = PrecomputeCache(blocker / 'cache', warn=warnings)
    assert cache.save(planner) is None and len(warnings) == 1
    assert cache.load(planner.map, planner.params) is None


def test_directory_keeps_at_most_max_entries(planner, tmp_path):
    """After a save, the least recently used entries beyond max_entries are deleted."""
    cache = PrecomputeCache(tmp_path, max_entries=2)
    paths = []
    for dim in (2, 3, 4):
        params = dataclasses.replace(planner.params, embedding_dim=dim)
        p = TourPlanner.precompute(planner.map, params)
        paths.append(cache.save(p))
        os.utime(paths[-1], (dim, dim))  # distinct, increasing modification times
    assert sorted(tmp_path.iterdir()) == sorted(paths[1:])


def test_default_directory_honours_the_environment(monkeypatch):
    """$TSP_MDS_PLANNER_CACHE_DIR overrides ~/.cache/tsp_mds_planner."""
    monkeypatch.setenv(precompute_cache.CACHE_DIR_ENV, '/somewhere/else')
    assert precompute_cache.default_cache_dir() == '/somewhere/else'
    monkeypatch.delenv(precompute_cache.CACHE_DIR_ENV)
    assert precompute_cache.default_cache_dir() == '~/.cache/tsp_mds_planner'
    assert str(PrecomputeCache('~/x').directory) == os.path.expanduser('~/x')


def test_entries_of_other_planner_code_are_not_loaded(planner, tmp_path, monkeypatch):
    """A change to the precompute's code changes the key: old entries are not used."""
    cache = PrecomputeCache(tmp_path)
    cache.save(planner)
    old_key = cache_key(planner.map, planner.params)
    monkeypatch.setattr(precompute_cache, '_code_digest', lambda: 'other code')
    assert cache_key(planner.map, planner.params) != old_key
    assert cache.load(planner.map, planner.params) is None


# Crafted entries: each would hang, loop or raise at every request if it were trusted.
CRAFTED = {
    'distances that are not the shortest': ('metric.table_approx',
                                            lambda d: d * np.float32(1.5)),
    'graph indices out of range': ('metric.graph_index', lambda i: i + 10**6),
    'infinite distances': ('metric.table_approx', lambda d: np.full_like(d, np.inf)),
    'grid_h = 0': ('triangulation.grid_h', lambda h: np.zeros_like(h)),
    'non-monotonic grid starts': ('triangulation.cell_start', lambda s: s[::-1].copy()),
    'infinite coordinates': ('vertex_coords', lambda c: np.full_like(c, np.inf)),
    'triangles out of range': ('triangulation.triangles', lambda t: t + 10**6),
}


@pytest.mark.parametrize('what', sorted(CRAFTED))
def test_crafted_entry_is_refused_deleted_and_rebuilt(planner, tmp_path, what):
    """An entry whose arrays break an invariant is a warning and a miss, and is replaced."""
    name, change = CRAFTED[what]
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, warn=warnings)
    path = cache.save(planner)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays[name] = change(arrays[name])
    with open(path, 'wb') as out:
        np.savez(out, **arrays)
    assert cache.load(planner.map, planner.params) is None, what
    assert len(warnings) == 1 and 'recomputing' in warnings[0]
    assert not path.exists(), 'the bad entry must be discarded'
    cache.save(planner)
    assert cache.load(planner.map, planner.params) is not None


def test_directory_size_is_bounded(planner, tmp_path):
    """Entries beyond max_bytes (least recently used first) are deleted after a save."""
    probe = PrecomputeCache(tmp_path / 'probe')
    size = probe.save(planner).stat().st_size
    cache = PrecomputeCache(tmp_path / 'c', max_bytes=int(2.5 * size))
    paths = []
    for dim in (2, 3, 4):
        params = dataclasses.replace(planner.params, embedding_dim=dim)
        paths.append(cache.save(TourPlanner.precompute(planner.map, params)))
        os.utime(paths[-1], (dim, dim))
    assert sorted((tmp_path / 'c').iterdir()) == sorted(paths[1:])


KEY_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
from tsp_mds_planner import MapParams
from tsp_mds_planner.cache import cache_key
from tsp_mds_planner.planner import build_map
print(cache_key(build_map([[0, 0], [4, 0], [4, 4], [0, 4]]), MapParams()))
"""


def test_only_precompute_code_is_in_the_key(tmp_path):
    """Editing plan() keeps every cached key; editing the triangulation changes them."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    source = Path(__file__).resolve().parents[1] / 'tsp_mds_planner'

    def key_after(edit_file, edit):
        root = tmp_path / edit_file.replace('/', '_')
        shutil.copytree(source, root / 'tsp_mds_planner',
                        ignore=shutil.ignore_patterns('__pycache__'))
        if edit:
            target = root / 'tsp_mds_planner' / edit_file
            text = target.read_text()
            target.write_text(text.replace(edit[0], edit[1], 1))
            assert target.read_text() != text
        out = subprocess.run([sys.executable, '-c', KEY_SCRIPT, str(root)], capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return out.stdout.strip()

    base = key_after('none', None)
    plan_edit = ("        report('evaluating', 0.0)\n",
                 "        report('evaluating', 0.0)  # edit\n")
    assert key_after('planner.py', plan_edit) == base
    assert key_after('triangulation.py', ('import math\n', 'import math  # edited\n')) != base


def test_entry_over_the_size_cap_is_not_written(planner, tmp_path):
    """An entry larger than max_bytes on its own is refused with a warning, nothing written."""
    warnings = Warnings()
    cache = PrecomputeCache(tmp_path, max_bytes=1000, warn=warnings)
    assert cache.save(planner) is None
    assert len(warnings) == 1 and 'not written' in warnings[0]
    assert not tmp_path.exists() or not any(tmp_path.iterdir())


def test_stale_temporary_files_are_removed_and_fresh_ones_counted(planner, tmp_path):
    """
    A temporary file a killed writer left (old) is removed by the next save.

    A fresh one (a concurrent writer's) is kept and counts towards max_bytes.
    """
    probe = PrecomputeCache(tmp_path / 'probe')
    size = probe.save(planner).stat().st_size
    directory = tmp_path / 'c'
    directory.mkdir()
    stale, fresh = directory / '.0123456789abcdef-old.tmp', directory / '.fedcba987654-new.tmp'
    for tmp in (stale, fresh):
        tmp.write_bytes(b'\0' * size)
    os.utime(stale, (0, 0))
    cache = PrecomputeCache(directory, max_bytes=int(2.5 * size))
    first = cache.save(planner)
    os.utime(first, (1, 1))
    params = dataclasses.replace(planner.params, embedding_dim=5)
    second = cache.save(TourPlanner.precompute(planner.map, params))
    assert not stale.exists() and fresh.exists()
    # fresh + second fill the cap: the older entry goes.
    assert not first.exists() and second.exists()
