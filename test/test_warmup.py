"""Warm start: warm_up() compiles or loads every kernel; later plans compile nothing."""

from __future__ import annotations

from conftest import TWO_ROOMS_BOUNDARY, TWO_ROOMS_WALLS
import numba
import numpy as np
import pytest
from tsp_mds_planner.errors import PrecomputeCancelled
from tsp_mds_planner.io.occupancy_grid import grid_to_polygons
from tsp_mds_planner.ordering.local_search import _tour_length as tour_length_kernel
from tsp_mds_planner.params import MapParams, MDS_METHODS, REFINE_MODES, SolverParams
from tsp_mds_planner.planner import TourPlanner
from tsp_mds_planner.tools import warmup
from tsp_mds_planner.tools.synthetic_maps import sample_goals


@pytest.fixture(scope='module')
def first_report() -> warmup.WarmUpReport:
    """Return the report of this process's first warm-up (compiles or loads every kernel)."""
    return warmup.warm_up()


def test_warm_up_is_idempotent(first_report):
    """A second warm-up finds every kernel in memory: nothing compiled, nothing loaded."""
    assert first_report.cache_dirs, 'the kernels have no writable on-disk cache'
    again = warmup.warm_up()
    assert again.compiled == ()
    assert again.loaded == 0
    assert again.cache_dirs == first_report.cache_dirs
    assert 'in memory already' in again.summary()


@pytest.mark.parametrize('method', MDS_METHODS)
def test_plans_after_warm_up_compile_nothing(first_report, method):
    """
    After warm-up, a precompute, a plan and a fleet plan in every refine mode compile nothing.

    They work.
    """
    goals = sample_goals(TourPlanner.from_rings(TWO_ROOMS_BOUNDARY, TWO_ROOMS_WALLS)
                         .map.components[0], 25, seed=3)
    with warmup.record_compilations() as compiled:
        planner = TourPlanner.from_rings(TWO_ROOMS_BOUNDARY, TWO_ROOMS_WALLS,
                                         MapParams(mds_method=method))
        lengths = {}
        for mode in REFINE_MODES:
            tour = planner.plan(goals, SolverParams(refine=mode, seed=1))
            assert sorted(tour.order.tolist()) == list(range(len(goals)))
            lengths[mode] = tour.length
            fleet = planner.plan_fleet(goals, goals[:2], SolverParams(refine=mode, seed=1),
                                       objective='minsum')
            assert sum(len(t.order) for t in fleet.tours) == len(goals)
    assert compiled == []
    # The geodesic refinement starts from the embedding one's result: never longer.
    assert lengths['geodesic'] <= lengths['embedding'] + 1e-9


def test_grid_conversion_after_warm_up_compiles_nothing(first_report):
    """After warm-up, converting another occupancy grid compiles no kernel."""
    cells = np.zeros((30, 40), dtype=np.int8)
    cells[10:20, 15:18] = 100
    cells[25, 5] = -1
    with warmup.record_compilations() as compiled:
        polygons = grid_to_polygons(cells, 0.1, min_obstacle_area=0.05)
    assert compiled == []
    assert len(polygons.obstacles) == 1  # the one-cell speck is dropped


def test_warm_up_cancelled():
    """A warm-up whose cancelled() is true stops with PrecomputeCancelled."""
    with pytest.raises(PrecomputeCancelled):
        warmup.warm_up(cancelled=lambda: True)


def test_start_warm_up_reports_from_its_thread(first_report):
    """start_warm_up runs the warm-up in a daemon thread and hands its report to on_done."""
    reports, errors = [], []
    thread = warmup.start_warm_up(on_done=reports.append, on_error=errors.append)
    assert thread.daemon
    thread.join(60)
    assert not errors and len(reports) == 1 and reports[0].compiled == ()


def test_check_option_passes_when_everything_is_cached(first_report, capsys):
    """``tsp_mds_warmup --check`` exits 0 when no kernel needs compiling and prints a summary."""
    assert warmup.main(['--check']) == 0
    assert capsys.readouterr().out.startswith('warm-up: ')


def test_record_compilations_lists_a_compilation():
    """A package kernel compiled inside the block is listed with its argument types."""
    # A fresh, uncached dispatcher of a package function: it must compile on its first call.
    fresh = numba.njit(tour_length_kernel.py_func)
    with warmup.record_compilations() as compiled:
        fresh(np.arange(3, dtype=np.int64), np.ones((3, 3)))
    assert len(compiled) == 1
    assert compiled[0].startswith(f'{tour_length_kernel.py_func.__module__}._tour_length(')
