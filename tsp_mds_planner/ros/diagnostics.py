"""The planner's ``diagnostic_msgs/DiagnosticStatus``, built from a :class:`PlannerStatus`."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ..service import MapState, PlannerStatus, stamp_text


def map_state_text(status: PlannerStatus) -> str:
    """
    Return the map state as shown.

    ``none``, ``precomputing <stage>``, ``ready`` or ``invalid: ...``.
    """
    if status.map_state == MapState.PRECOMPUTING:
        return f'precomputing {status.stage}'.rstrip()
    if status.map_state == MapState.INVALID:
        return f'invalid: {status.map_error}'
    return status.map_state.value


def _timings(values: dict) -> str:
    return ', '.join(f'{k}={v:.3f}' for k, v in values.items())


def diagnostic_status(status: PlannerStatus, name: str, map_source: str) -> DiagnosticStatus:
    """
    One ``DiagnosticStatus`` named ``<name>: planner``.

    WARN when a map or request was rejected, OK otherwise, with every figure of the status as a
    key/value.
    """
    state = map_state_text(status)
    pairs = {
        'map state': state, 'map source': map_source, 'map frame': status.map_frame,
        'map vertices': status.map_vertices, 'map obstacles': status.map_obstacles,
        'embedding dim': status.embedding_dim, 'stress': status.stress,
        'precompute seconds': status.precompute_seconds,
        'precompute timings': _timings(status.precompute_timings),
        'precompute cache': status.cache_state, 'occupancy grid': status.grid_summary,
        'map stamp': stamp_text(status.map_stamp), 'map age': status.map_age,
        'unchanged maps': status.unchanged_maps, 'coalesced maps': status.coalesced_maps,
        'preparations': status.preparations,
        'last request': status.last_request, 'last error code': status.last_error.name,
        'goals': status.last_goals, 'skipped goals': status.last_skipped,
        'tour length': status.last_length, 'plan seconds': status.last_plan_seconds,
        'plan timings': _timings(status.last_plan_timings),
        'planning': status.planning or 'idle',
        'planning best length': status.planning_best_length,
        'pending requests': status.pending_requests,
        'answered requests': status.answered_requests,
        'rejected requests': status.rejected_requests,
        'dropped requests': status.dropped_requests,
        'cancelled requests': status.cancelled_requests,
    }
    values = [KeyValue(key=k, value=f'{v:.6g}' if isinstance(v, float) else str(v))
              for k, v in pairs.items()]
    return DiagnosticStatus(
        level=DiagnosticStatus.OK if status.healthy else DiagnosticStatus.WARN,
        name=f'{name}: planner', hardware_id=name,
        message=f'map {state}; last request {status.last_request}', values=values)
