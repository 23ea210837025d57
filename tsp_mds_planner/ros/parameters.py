"""
ROS parameters generated from the parameter schema (:mod:`tsp_mds_planner.params`).

Every executable declares its parameters with :func:`declare`, reads them with :func:`read`
and validates changes with :func:`validator`: descriptors, ranges, types and messages all come
from the dataclasses' :class:`~tsp_mds_planner.params.ParamSpec`, so they cannot drift.

Parameters are declared with dynamic typing and typed by the schema instead: an integer given
for a float (``-p robot_radius:=1``) is accepted, and a wrong type (``-p embedding_dim:=abc``)
gets one error line naming the parameter and the expected type (exit code 2 at start-up, a
refused set at run time) rather than rclpy's type exception.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..errors import InvalidParameterError, PlannerInputError
from ..params import ParamSpec, specs

_P = TypeVar('_P')


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ``ParameterDescriptor`` of a schema parameter (type and range in its text)."""
    kind = spec.kind.__name__
    allowed = spec.range_text()
    desc = ParameterDescriptor(
        name=spec.name, description=spec.description, read_only=spec.read_only,
        dynamic_typing=True,
        additional_constraints=f'type {kind}' + (f', {allowed}' if allowed else ''))
    bounded = spec.low is not None and spec.high is not None
    if bounded and spec.kind is int:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    elif bounded and spec.kind is float:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    return desc


def declare(node: Node, classes: Sequence[type], defaults: dict[str, Any] | None = None, *,
            strict: bool = True) -> dict[str, str]:
    """
    Declare every parameter of the dataclasses ``classes`` (``defaults`` overrides some).

    A command-line or params-file value outside the schema raises
    :class:`~tsp_mds_planner.errors.InvalidParameterError` (``strict``), or, with ``strict``
    False (a lifecycle node, whose configure reports it), is left out: the parameter keeps its
    default, and the returned dict maps its name to the schema's message.
    """
    defaults = defaults or {}
    all_specs = [s for cls in classes for s in specs(cls)]
    # Check the command-line and params-file overrides first, so that a bad one is reported in
    # the schema's words rather than as rclpy's range or type exception.
    overrides = getattr(node, '_parameter_overrides', {})
    refused: dict[str, str] = {}
    for spec in all_specs:
        if spec.name in overrides:
            try:
                spec.coerce(overrides[spec.name].value)
            except InvalidParameterError as err:
                if strict:
                    raise
                refused[spec.name] = str(err)

    def entries(refused_ones: bool) -> list[tuple[str, Any, ParameterDescriptor]]:
        return [(s.name, defaults.get(s.name, s.default), descriptor(s)) for s in all_specs
                if (s.name in refused) == refused_ones]
    try:
        node.declare_parameters('', entries(False))
        if refused:
            node.declare_parameters('', entries(True), ignore_override=True)
    except InvalidParameterValueException as err:
        raise InvalidParameterError(str(err)) from None
    return refused


def values(node: Node, classes: Sequence[type],
           changes: Sequence[Parameter] = ()) -> dict[str, Any]:
    """Return the current values of the parameters of ``classes``, with ``changes`` applied."""
    out = {s.name: node.get_parameter(s.name).value for cls in classes for s in specs(cls)}
    out.update({p.name: p.value for p in changes if p.name in out})
    return out


def read(node: Node, cls: type[_P], changes: Sequence[Parameter] = ()) -> _P:
    """Build the dataclass ``cls`` from the node's parameters (raises InvalidParameterError)."""
    return cls.from_mapping(values(node, [cls], changes))


def validator(node: Node, classes: Sequence[type],
              check: Callable[[dict[str, Any]], None] | None = None
              ) -> Callable[[list[Parameter]], SetParametersResult]:
    """Return an on-set-parameters callback that validates changes against the schema."""
    def validate(changes: list[Parameter]) -> SetParametersResult:
        try:
            merged = values(node, classes, changes)
            for cls in classes:
                cls.from_mapping(merged)
            if check is not None:
                check(merged)
        except PlannerInputError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)
    return validate


def run(name: str, make_node: Callable[[], Node], args: Sequence[str] | None = None,
        spin: Callable[[Node], int | None] = rclpy.spin) -> int:
    """
    Run a node until ``spin`` returns, Ctrl-C or an external shutdown.

    Return the exit code (``spin``'s, else 0).

    Invalid start-up parameters (or another input error while constructing or running the
    node, such as an unreadable file) give one log line and exit code 2.
    """
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        code = spin(node) or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PlannerInputError as err:
        rclpy.logging.get_logger(name).error(str(err))
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
