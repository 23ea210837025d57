"""
Error types of the planner core.

Every error that bad *input* can cause derives from :class:`PlannerInputError`; the CLI maps it
to exit code 2 and the node to a log line plus a diagnostics entry. Anything else is a bug.
"""


class PlannerError(Exception):
    """Base class of all errors raised by :mod:`tsp_mds_planner`."""


class PlannerInputError(PlannerError, ValueError):
    """The input (map, goals, parameters or file) is invalid; the message says why."""


class InvalidMapError(PlannerInputError):
    """The polygon map (or map file) cannot be used."""


class InvalidGoalsError(PlannerInputError):
    """The goal set (or goals file) cannot be used."""


class UnreachableGoalError(InvalidGoalsError):
    """Some goals lie in different connected components of the free space."""


class InvalidParameterError(PlannerInputError):
    """A planner parameter is out of range or of the wrong kind."""


class Cancelled(PlannerError):
    """Work was cancelled (superseded, stopped or cancelled by the caller)."""


class PrecomputeCancelled(Cancelled):
    """A map precompute was cancelled (a newer map superseded it, or the service stopped)."""


class PlanCancelled(Cancelled):
    """A request was cancelled while it was being planned."""


class InvalidArraysError(PlannerError, ValueError):
    """Saved arrays (a cache entry) violate an invariant of the class they are loaded into."""
