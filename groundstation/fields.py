"""Reading user files field by field: YAML with line numbers, typed reads that name the field.

Missions (``mission.py``) and shows (``show.py``) are both YAML mappings checked key by key.
This module holds what they share: ``read_yaml`` turns a file into plain dicts, lists and scalars
plus a map from field paths (``vehicles[1].goal_m``) to YAML lines, and ``Reader`` reads typed
values out of them, raising one ``MissionError`` per problem that names the field path and line
(``gs`` exits 2 with it). Nothing here knows what a mission is.
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
import unicodedata
from pathlib import Path
from typing import NoReturn

import numpy as np
import yaml
from numpy.typing import ArrayLike

from groundstation.arrays import FloatArray
from groundstation.errors import MissionError

#: Vehicle ids become MCAP topic names (``/mavlink/<id>/rx``) and table columns, so they are
#: kept to ASCII letters, digits, ``_``, ``-`` and ``.``, starting with a letter or digit
#: (docs/missions.md).
#: The YAML parser for user files: libyaml's (``yaml.CSafeLoader``, with the same node marks,
#: hence the same line numbers) where PyYAML was built with it, else PyYAML's own.
FAST_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
ID_RULE = "1 to 64 characters: ASCII letters, digits, '_', '-' and '.', starting with a letter or digit"


def join(path: str, key: object) -> str:
    """``join("limits", "velocity_max_mps")`` is ``limits.velocity_max_mps``."""
    return f"{path}.{key}" if path else str(key)


def read_yaml(path: str | Path, what: str = "mission") -> tuple[dict[str, object], dict[str, int]]:
    """Read a YAML mapping from ``path``: ``(data, lines)`` with ``lines[field_path]`` the line of
    each key (or of each list item). Every problem is a ``MissionError`` naming the file: missing,
    unreadable, not UTF-8, bad YAML (with its line), empty, not a mapping, duplicate keys,
    recursive aliases. ``what`` names the expected content in those messages."""
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(where, "file not found") from None
    except IsADirectoryError:
        raise MissionError(where, f"is a directory, expected a {what} YAML file") from None
    except UnicodeDecodeError:
        raise MissionError(where, "not a text file (expected UTF-8 YAML)") from None
    except OSError as e:
        raise MissionError(where, f"cannot read file: {e.strerror or e}") from None
    try:
        try:  # libyaml's parser where installed: 5-10x faster on a 100-vehicle show
            root = yaml.compose(text, Loader=FAST_LOADER)
        except yaml.YAMLError:  # a bad file: parsed again by PyYAML, for its messages
            root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        problem = e.problem or e.context or "syntax error"
        raise MissionError(where, f"not valid YAML: {problem}", mark.line + 1 if mark is not None else None) from None
    except yaml.YAMLError as e:
        raise MissionError(where, f"not valid YAML: {e}") from None
    if root is None:
        raise MissionError(where, f"empty file, expected a {what} mapping (name, ...)")
    if not isinstance(root, yaml.MappingNode):
        raise MissionError(
            where, f"expected a mapping of {what} keys (name, ...) at the top level", root.start_mark.line + 1
        )
    lines: dict[str, int] = {"": root.start_mark.line + 1}
    data = _plain_mapping(root, "", lines, yaml.constructor.SafeConstructor(), {id(root)})
    return data, lines


def _plain(
    node: yaml.Node,
    path: str,
    lines: dict[str, int],
    constructor: yaml.constructor.SafeConstructor,
    ancestors: set[int],
) -> object:
    """A composed YAML node as plain dicts/lists/scalars, recording ``lines[field_path]``.

    A mapping entry's line is the line of its key; a list item's line is where the item starts.
    Duplicate keys (which PyYAML would silently overwrite) and recursive aliases are errors.
    """
    line = node.start_mark.line + 1
    if id(node) in ancestors:
        raise MissionError(path or "mission", "recursive YAML alias", line)
    if isinstance(node, yaml.ScalarNode):
        try:
            return constructor.construct_object(node, deep=True)
        except yaml.YAMLError as e:
            raise MissionError(path or "mission", f"unsupported YAML value ({e.problem})", line) from None
    ancestors = ancestors | {id(node)}
    if isinstance(node, yaml.SequenceNode):
        items = []
        for i, item in enumerate(node.value):
            child = f"{path}[{i}]"
            lines[child] = item.start_mark.line + 1
            items.append(_plain(item, child, lines, constructor, ancestors))
        return items
    return _plain_mapping(node, path, lines, constructor, ancestors)


def _plain_mapping(
    node: yaml.MappingNode,
    path: str,
    lines: dict[str, int],
    constructor: yaml.constructor.SafeConstructor,
    ancestors: set[int],
) -> dict[str, object]:
    """``_plain`` of a mapping node (``ancestors`` includes it): a dict keyed by the plain names."""
    line = node.start_mark.line + 1
    try:
        constructor.flatten_mapping(node)  # YAML merge keys (<<: *anchor)
    except yaml.YAMLError as e:
        raise MissionError(path or "mission", f"bad YAML merge ({e.problem})", line) from None
    out: dict[str, object] = {}
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            raise MissionError(path or "mission", "keys must be plain names", key_node.start_mark.line + 1)
        key = key_node.value
        child = join(path, key)
        key_line = key_node.start_mark.line + 1
        if key in out:
            raise MissionError(child, f"duplicate key (first given on line {lines[child]})", key_line)
        lines[child] = key_line
        out[key] = _plain(value_node, child, lines, constructor, ancestors)
    return out


def kind_of(value: object) -> str:
    """How a value reads in an error message: 'a string', 'a boolean', ..."""
    if value is None:
        return "null"
    if isinstance(value, (bool, np.bool_)):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, numbers.Real):
        return f"a number ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return f"a {type(value).__name__}"


def fmt(x: float) -> str:
    return f"{float(x):.6g}"


def fmt_vec(a: ArrayLike) -> str:
    return "[" + ", ".join(fmt(x) for x in np.asarray(a).ravel()) + "]"


def _control_character(text: str) -> str | None:
    """The first control or other non-printable character of ``text``, as its escape, or None."""
    for ch in text:
        if unicodedata.category(ch)[0] == "C":
            return repr(ch)[1:-1]
    return None


class Reader:
    """Typed reads from a plain mapping; each failure is a ``MissionError`` with the field path
    and, when the data came from YAML (``read_yaml``), its line."""

    def __init__(self, lines: dict[str, int] | None) -> None:
        self.lines = lines or {}

    def fail(self, path: str, message: str, line_of: str | None = None) -> NoReturn:
        raise MissionError(path, message, self.lines.get(path if line_of is None else line_of))

    def mapping(
        self,
        value: object,
        path: str,
        keys: tuple[tuple[str, ...], tuple[str, ...]],
        foreign: dict[str, str] | None = None,
    ) -> dict[str, object]:
        """A mapping with exactly the allowed keys: all of ``keys[0]`` (required), any of
        ``keys[1]``. ``foreign`` maps keys that belong to another kind of file to the reason
        they are refused here (a mission's ``goal_m`` in a show)."""
        required, optional = keys
        allowed = required + optional
        if not isinstance(value, dict):
            self.fail(
                path or "mission",
                f"expected a mapping with keys {', '.join(allowed)}; got {kind_of(value)}",
                line_of=path,
            )
        for key in value:
            if foreign and key in foreign:
                self.fail(join(path, key), foreign[key])
            if key not in allowed:
                message = f"unknown key {str(key)!r}"
                close = difflib.get_close_matches(str(key), allowed, n=1)
                if close:
                    message += f" (did you mean {close[0]!r}?)"
                self.fail(join(path, key), f"{message}; allowed keys: {', '.join(allowed)}")
        for key in required:
            if key not in value:
                self.fail(join(path, key), "required key is missing", line_of=path)
        return value

    def number(self, value: object, path: str) -> float:
        """A finite real number (booleans are not numbers)."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            hint = ""
            if isinstance(value, str):
                try:
                    float(value)
                    hint = " (YAML reads e.g. 1e3 as text: write 1.0e+3)"
                except ValueError:
                    pass
            self.fail(path, f"expected a number, got {kind_of(value)}{hint}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(path, f"must be finite, got {x}")
        return x

    def positive(self, value: object, path: str) -> float:
        x = self.number(value, path)
        if x <= 0:
            self.fail(path, f"must be > 0, got {fmt(x)}")
        return x

    def vector(self, value: object, path: str, n: int) -> FloatArray:
        """Exactly ``n`` finite numbers."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"expected {n} numbers, got {kind_of(value)}")
        if len(value) != n:
            self.fail(path, f"expected {n} numbers, got {len(value)}")
        return np.array([self.number(x, f"{path}[{i}]") for i, x in enumerate(value)], dtype=float)

    def per_axis_positive(self, value: object, path: str) -> FloatArray:
        """A positive scalar (same for x, y, z) or three positive numbers ``[x, y, z]``."""
        if isinstance(value, (list, tuple, np.ndarray)):
            out = self.vector(value, path, 3)
            for i, x in enumerate(out):
                if x <= 0:
                    self.fail(f"{path}[{i}]", f"must be > 0, got {fmt(x)}")
            return out
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            self.fail(path, f"expected a number or [x, y, z], got {kind_of(value)}")
        return np.full(3, self.positive(value, path))

    def string(self, value: object, path: str) -> str:
        """A non-empty string without control characters (newlines, tabs, escapes: they would
        break the printed tables and the logs)."""
        if not isinstance(value, str):
            self.fail(path, f"expected a string, got {kind_of(value)}")
        if not value.strip():
            self.fail(path, "must not be empty")
        bad = _control_character(value)
        if bad is not None:
            self.fail(path, f"must not contain control characters, got '{bad}' in {value!r}")
        return value

    def identifier(self, value: object, path: str) -> str:
        """A vehicle id: ``ID_PATTERN`` (it becomes part of MCAP topic names)."""
        text = self.string(value, path)
        if not ID_PATTERN.fullmatch(text):
            self.fail(path, f"{text!r} is not a valid id: use {ID_RULE}")
        return text

    def boolean(self, value: object, path: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            self.fail(path, f"expected true or false, got {kind_of(value)}")
        return bool(value)
