"""
Reading bounded UTF-8 text and strict YAML, with one-line errors (shared by the map readers).

Both :mod:`~tsp_mds_planner.io.map_files` (map and goals files) and
:mod:`~tsp_mds_planner.io.map_server` (map_server YAMLs) read their files through here, so a
file is refused for the same reasons with the same message whichever reader meets it. Every
problem raises the caller's error type (:class:`~tsp_mds_planner.errors.InvalidMapError` or
:class:`~tsp_mds_planner.errors.InvalidGoalsError`) with one line ``<source>: <where>: <problem>``.
"""

from __future__ import annotations

import os
import re
from typing import Any, NoReturn

import yaml

from ..errors import InvalidGoalsError, InvalidMapError

__all__ = ['ErrorType', 'MAX_INT_CHARS', 'MAX_TEXT_BYTES', 'StrictLoader', 'fail',
           'first_content_line', 'load_yaml', 'read_text', 'short']

#: Largest map or goals text file read (bytes); the largest published CTU maps are below 2 MB.
MAX_TEXT_BYTES = 64 * 2**20
#: Longest integer literal read (characters): no map needs more, and Python refuses to convert
#: integers of over 4300 digits.
MAX_INT_CHARS = 40
#: Longest repr of a value quoted in an error message (characters).
MAX_REPR = 60

ErrorType = type[InvalidMapError] | type[InvalidGoalsError]


def short(value: Any) -> str:
    """Return a one-line, bounded repr of a value for error messages."""
    text = repr(value).replace('\n', ' ')
    return text if len(text) <= MAX_REPR else text[:MAX_REPR - 3] + '...'


def fail(error: ErrorType, source: str, where: str | None, problem: str) -> NoReturn:
    """Raise ``error`` with the one-line message ``source: where: problem``."""
    parts = [source] + ([where] if where else []) + [problem]
    raise error(': '.join(parts).replace('\n', ' '))


def read_text(path: str | os.PathLike, error: ErrorType) -> tuple[str, str]:
    """Read a UTF-8 text file; return (source, text) or raise ``error`` with a clear reason."""
    source = os.fspath(path)
    if isinstance(source, bytes):
        source = os.fsdecode(source)
    try:
        with open(source, 'rb') as stream:
            raw = stream.read(MAX_TEXT_BYTES + 1)  # bounded: the path may be a device or pipe
    except FileNotFoundError:
        fail(error, source, None, 'no such file')
    except IsADirectoryError:
        fail(error, source, None, 'is a directory, not a file')
    except PermissionError:
        fail(error, source, None, 'permission denied')
    except OSError as exc:
        fail(error, source, None, f'cannot read: {exc.strerror or exc}')
    if len(raw) > MAX_TEXT_BYTES:
        fail(error, source, None, f'larger than the limit of {MAX_TEXT_BYTES} bytes')
    try:
        text = raw.decode('utf-8-sig')  # -sig: tolerate a byte order mark
    except UnicodeDecodeError as exc:
        fail(error, source, None, f'not a UTF-8 text file (byte {exc.start})')
    return source, text


def first_content_line(text: str) -> str:
    """Return the first line that is neither blank nor a whole-line ``#`` comment."""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped and not stripped.startswith('#'):
            return stripped
    return ''


# --------------------------------------------------------------------------------------------
# YAML


class StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate mapping keys (PyYAML silently keeps the last one)."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            seen: set = set()
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:  # unhashable key: the base class reports it
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        None, None, f'duplicate key {short(key)}', key_node.start_mark)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.Node) -> int:
        """Refuse overlong integers with their position (int() would raise without one)."""
        text = self.construct_scalar(node)
        if len(text) > MAX_INT_CHARS:
            raise yaml.constructor.ConstructorError(
                None, None, f'integer with {len(text)} characters (at most {MAX_INT_CHARS})',
                node.start_mark)
        return super().construct_yaml_int(node)


StrictLoader.add_constructor('tag:yaml.org,2002:int', StrictLoader.construct_yaml_int)


# PyYAML follows YAML 1.1, where `1e-3` (no dot) is a string; YAML 1.2 and users read it as a
# number, so resolve it as a float.
StrictLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def load_yaml(text: str, source: str, error: ErrorType) -> Any:
    """Parse YAML text; syntax errors become one-line ``error`` messages with a line number."""
    try:
        return yaml.load(text, Loader=StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f'line {mark.line + 1}, column {mark.column + 1}' if mark else None
        problem = exc.problem or exc.context or 'invalid YAML'
        fail(error, source, where, f'YAML syntax error: {problem}')
    except yaml.YAMLError as exc:
        fail(error, source, None, f'YAML syntax error: {exc}')
    except RecursionError:
        fail(error, source, None, 'YAML syntax error: nesting too deep')
