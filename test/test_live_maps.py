"""The live-maps benchmark's report: each target is judged from the figures (no node here)."""

from tsp_mds_planner.bench.live_maps import target_rows


def _map_result(**changes):
    result = {'calls': 12, 'answered_with_tour': 12, 'planning_time': {'p95': 0.05,
                                                                       'median': 0.04},
              'preparations': 1, 'unchanged_maps': 11, 'map_age_reported_max': 3.0, 'P': 2.0,
              'maps_published': 12, 'planned_on_newest': 12, 'timeout_naming_policy': 0,
              'robot_radius': 0.0, 'call_seconds': 120.0, 'preparation_seconds': [30.0],
              'first_ready_s': 30.0}
    result.update(changes)
    return result


def test_each_target_is_met_or_not_by_its_figures():
    """A figure beyond its target turns that row's verdict to not met, and only that one."""
    good = {'unchanged': _map_result(), 'changing': _map_result(preparations=5),
            'wait_for_newest': _map_result(),
            'small_beside_large': {'round_trip': {'count': 20, 'p95': 0.05, 'median': 0.02,
                                                  'max': 0.1}, 'while_large_still_running': 20},
            'mixed': {'requests': 2000, 'answered': {'service': 667, 'action': 667,
                                                     'topic': 666}, 'seconds': 100.0,
                      'rss_mib': {'after_warm': 250.0, 'end': 260.0},
                      'rss_growth_after_warm_mib': 10.0}}
    assert [met for *_, met in target_rows(good)] == [True] * 5
    bad = dict(good)
    bad['unchanged'] = _map_result(preparations=2)
    bad['changing'] = _map_result(map_age_reported_max=5.5)  # 2P + 1 = 5
    bad['wait_for_newest'] = _map_result(planned_on_newest=11)
    bad['small_beside_large'] = {**good['small_beside_large'],
                                 'round_trip': {'count': 20, 'p95': 0.31, 'median': 0.1,
                                                'max': 0.4}}
    bad['mixed'] = {**good['mixed'], 'rss_growth_after_warm_mib': 51.0}
    assert [met for *_, met in target_rows(bad)] == [False] * 5
