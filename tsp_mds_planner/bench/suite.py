"""
The benchmark suite: instances, where their maps live, the seed paper's figures.

CTU instances name their map ``ctu/<file>.yaml``; these files are not part of the package. They
are read from a CTU maps folder laid out as ``yaml/*.yaml`` (read here) plus ``original/*.txt``
(the files they were converted from, with ``SOURCES.md``): ``--ctu-dir``, else the environment
variable :data:`CTU_MAPS_ENV`, else ``../shared/maps/ctu`` beside the source tree (see
:func:`default_ctu_dir`). The synthetic maps are the package's ``config/maps/*.yaml``, written
by :mod:`tsp_mds_planner.tools.synthetic_maps`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import os
from pathlib import Path
import sys
from typing import Sequence

import numpy as np

from ..geometry.polygon_map import PolygonMap
from ..io.map_files import load_map, MapFile
from ..tools.synthetic_maps import sample_goals

__all__ = [
    'CTU_MAPS_ENV', 'CTU_PREFIX', 'FULL_SUITE', 'GOAL_CLEARANCE', 'Instance', 'MapLocations',
    'PAPER_ROWS', 'PAPER_TABLE', 'PAPER_TBA_MEAN_PDM', 'QUICK_SUITE', 'REAL_INSTANCES',
    'SuiteError', 'build_suite', 'default_ctu_dir', 'default_maps_dir', 'load_suite_map',
]

#: Environment variable naming the CTU maps folder (``yaml/`` and ``original/`` inside).
CTU_MAPS_ENV = 'TSP_MDS_PLANNER_CTU_MAPS'
#: Map names starting with this are CTU maps, resolved in the CTU maps folder.
CTU_PREFIX = 'ctu/'
#: Clearance (m) of generated goals from obstacles: keeps them off the boundary, where a point
#: would sit on a polygon edge.
GOAL_CLEARANCE = 0.05
#: Generated goal sets of n goals use the seed ``GOAL_SEED_BASE + n``.
GOAL_SEED_BASE = 1000

#: Seed Table rows (problem names of the paper's Table) behind our instances.
PAPER_ROWS = {
    'complex2_8': 'complex2', 'potholes17': 'potholes', 'dense53': 'dense_4',
    'potholes_68': 'potholes_2', 'jh_80': 'jh_2', 'pb_104': 'pb_4', 'ta_141': 'ta_2',
    'h2_168': 'h2_5', 'potholes_282': 'potholes_1', 'pb_415': 'pb_1.5', 'h2_568': 'h2_2',
    'ta_574': 'ta_1',
}

#: The seed's Table (TBA columns) for those rows: L_opt, PDM, PDB, T, T_MDS, T_SOM, embedding m.
PAPER_TABLE = {
    'complex2': (58.5, 0.0, 0.0, 0.03, 0.02, 0.0, 5),
    'potholes': (88.5, 1.58, 0.0, 0.37, 0.28, 0.01, 5),
    'dense_4': (179.1, 14.35, 7.98, 0.18, 0.03, 0.07, 10),
    'potholes_2': (154.5, 5.05, 3.24, 0.56, 0.28, 0.15, 5),
    'jh_2': (201.9, 5.45, 1.98, 0.68, 0.35, 0.21, 5),
    'pb_4': (654.6, 3.67, 1.56, 0.44, 0.04, 0.35, 5),
    'ta_2': (328.0, 17.01, 13.26, 0.86, 0.37, 0.44, 10),
    'h2_5': (943.0, 12.26, 9.05, 2.71, 1.04, 0.61, 10),
    'potholes_1': (277.3, 8.26, 6.02, 3.44, 0.26, 2.44, 5),
    'pb_1.5': (839.6, 8.83, 7.36, 5.62, 0.04, 5.17, 5),
    'h2_2': (1316.2, 28.66, 24.94, 24.81, 13.47, 7.23, 10),
    'ta_1': (541.1, 18.85, 14.64, 15.42, 6.98, 7.33, 10),
}
PAPER_TBA_MEAN_PDM = 8.35

#: Instances with the seed's own goals and its L_opt (checked against the reference).
REAL_INSTANCES = {'potholes17': 88.5, 'dense53': 179.1}

#: (instance name, map name, n or None for the file's goals). ``ctu/`` maps are read from the
#: CTU maps folder, the others from the package's maps directory.
FULL_SUITE: tuple[tuple[str, str, int | None], ...] = (
    ('complex2_8', 'ctu/complex2.yaml', 8),
    ('potholes17', 'ctu/potholes17.yaml', None),
    ('dense53', 'ctu/dense53.yaml', None),
    ('potholes_68', 'ctu/potholes17.yaml', 68),
    ('jh_80', 'ctu/jh.yaml', 80),
    ('pb_104', 'ctu/pb.yaml', 104),
    ('ta_141', 'ctu/ta.yaml', 141),
    ('h2_168', 'ctu/h2.yaml', 168),
    ('potholes_282', 'ctu/potholes17.yaml', 282),
    ('pb_415', 'ctu/pb.yaml', 415),
    ('h2_568', 'ctu/h2.yaml', 568),
    ('ta_574', 'ctu/ta.yaml', 574),
    ('warehouse_120', 'ctu/warehouse.yaml', 120),
    ('large_200', 'ctu/large.yaml', 200),
    ('default_60', 'default.yaml', None),
    ('corridors_40', 'corridors.yaml', None),
    ('concave_boundary_80', 'concave_boundary.yaml', None),
    ('syn_warehouse_100', 'warehouse.yaml', None),
    ('convex_clutter_120', 'convex_clutter.yaml', None),
    ('rooms_doors_150', 'rooms_doors.yaml', None),
    ('dense_grid_250', 'dense_grid.yaml', None),
)
QUICK_SUITE = ('complex2_8', 'potholes17', 'dense53', 'jh_80', 'pb_104', 'default_60',
               'corridors_40', 'convex_clutter_120')


class SuiteError(ValueError):
    """An instance name, a map or a goal set of the suite is unknown or unusable."""


def _source_root() -> Path:
    """Return the directory above the package (the repository root in a source checkout)."""
    return Path(__file__).resolve().parents[2]


def default_maps_dir() -> Path:
    """``config/maps`` of the source tree, else of the installed share directory."""
    here = _source_root() / 'config' / 'maps'
    if here.is_dir():
        return here
    return Path(sys.prefix) / 'share' / 'tsp_mds_planner' / 'config' / 'maps'


def default_ctu_dir(root: Path | None = None) -> Path:
    """
    Return the CTU maps folder: ``$TSP_MDS_PLANNER_CTU_MAPS``, else ``<root>/../shared/maps/ctu``.

    Parameters
    ----------
    root : Path, optional
        Repository root the relative default is taken from (default: the source tree holding
        this package). The folder need not exist: outside a checkout next to the project's
        shared data it usually does not.

    """
    env = os.environ.get(CTU_MAPS_ENV)
    if env:
        return Path(env)
    return Path(root or _source_root()) / '..' / 'shared' / 'maps' / 'ctu'


@dataclass(frozen=True)
class MapLocations:
    """Where the suite's maps are: the package's maps and the CTU maps folder."""

    maps_dir: Path
    ctu_dir: Path

    @classmethod
    def default(cls, maps_dir: Path | None = None, ctu_dir: Path | None = None) -> MapLocations:
        """Locations; :func:`default_maps_dir` / :func:`default_ctu_dir` for those not given."""
        return cls(Path(maps_dir) if maps_dir else default_maps_dir(),
                   Path(ctu_dir) if ctu_dir else default_ctu_dir())

    def path(self, map_name: str) -> Path:
        """
        File of a suite map name (``ctu/<file>`` or a file of the maps directory).

        Raises
        ------
        SuiteError
            If the file does not exist (for CTU maps: naming the folder and how to set it).

        """
        if map_name.startswith(CTU_PREFIX):
            path = self.ctu_dir / 'yaml' / map_name[len(CTU_PREFIX):]
            if not path.is_file():
                raise SuiteError(
                    f'CTU map {map_name} not found at {path}: give the CTU maps folder '
                    f'(with yaml/ inside) by --ctu-dir or {CTU_MAPS_ENV}')
        else:
            path = self.maps_dir / map_name
            if not path.is_file():
                raise SuiteError(f'map {map_name} not found at {path} (--maps-dir)')
        return path


@dataclass
class Instance:
    """One benchmark instance: a map name, its goals and where they come from."""

    name: str
    map_file: str
    goals: np.ndarray
    goal_source: str
    paper_row: str | None = None


@lru_cache(maxsize=None)
def _load(path: Path) -> tuple[PolygonMap, MapFile]:
    mfile = load_map(path)
    return PolygonMap.from_rings(mfile.boundary, mfile.obstacles), mfile


def load_suite_map(path: Path) -> tuple[PolygonMap, MapFile]:
    """Polygon map and map file of ``path``, built once per path and process."""
    return _load(Path(path).resolve())


def build_suite(names: Sequence[str] | None, locations: MapLocations,
                quick: bool = False) -> list[Instance]:
    """
    Instances of the suite (all, the quick subset, or those named), goals included.

    Goal sets of CTU maps without public goals are drawn by
    :func:`~tsp_mds_planner.tools.synthetic_maps.sample_goals` in the largest free-space
    component (clearance :data:`GOAL_CLEARANCE`, seed ``1000 + n``); the other instances use the
    goals of their map file.

    Raises
    ------
    SuiteError
        For an unknown instance name, a missing map file or a map without goals.

    """
    table = {name: (f, n) for name, f, n in FULL_SUITE}
    if names:
        unknown = [n for n in names if n not in table]
        if unknown:
            raise SuiteError(f'unknown instances: {", ".join(unknown)} '
                             f'(known: {", ".join(table)})')
        chosen = list(names)
    else:
        chosen = list(QUICK_SUITE if quick else table)
    out = []
    for name in chosen:
        map_file, n = table[name]
        pmap, mfile = load_suite_map(locations.path(map_file))
        if n is None:
            if mfile.goals is None:
                raise SuiteError(f'{map_file} has no goals')
            goals, source = np.asarray(mfile.goals, dtype=float), f'goals of {map_file}'
        else:
            seed = GOAL_SEED_BASE + n
            goals = sample_goals(pmap.components[0], n, seed, clearance=GOAL_CLEARANCE)
            source = (f'sample_goals(largest component, n={n}, seed={seed}, '
                      f'clearance={GOAL_CLEARANCE})')
        out.append(Instance(name=name, map_file=map_file, goals=goals, goal_source=source,
                            paper_row=PAPER_ROWS.get(name)))
    return out
