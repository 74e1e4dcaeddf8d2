"""Reading spec YAML safely: no Python tags, no duplicate keys, bounded size, depth and node count.

:func:`load_yaml` is :func:`yaml.safe_load` with three more refusals, each a
:class:`~maglev_cli.errors.SpecError`: a key given twice in one mapping (naming
the key and both lines), a document nested deeper than
:data:`~maglev_cli.spec.limits.MAX_YAML_DEPTH`, and one with more than
:data:`~maglev_cli.spec.limits.MAX_YAML_NODES` nodes (aliases counted at every
use, so an alias bomb is refused before it is walked).
"""

from __future__ import annotations

import copy
from typing import Any

import yaml

from maglev_cli.errors import SpecError
from maglev_cli.spec.limits import MAX_YAML_DEPTH, MAX_YAML_NODES


# The last document parsed, by its text: the CLI's key pre-check (spec.keys.quick_check_file) and
# load_spec read the same file one after the other, and a second parse costs ~10 ms of the start-up.
# Only successful parses are kept; callers get a deep copy, so the cached tree is never changed.
_LAST_PARSED: tuple[str, Any] | None = None


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe loader that refuses a mapping with the same key twice."""

    def construct_mapping(self, node, deep=False):
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # yaml's own error follows (an unhashable key)
            line = key_node.start_mark.line + 1
            if key in seen:
                raise SpecError(self._path_of(node, key), f"key {key!r} is given twice (lines {seen[key]} and {line})")
            seen[key] = line
        return super().construct_mapping(node, deep=deep)

    def _path_of(self, node, key) -> str:
        path = self._paths.get(id(node), "")
        return f"{path}.{key}" if path else str(key)

    def construct_document(self, node):
        self._paths = _node_paths(node)
        return super().construct_document(node)


def _node_paths(root) -> dict[int, str]:
    """Dotted key path of every mapping node (for messages), walked without recursion and depth-checked."""
    paths: dict[int, str] = {}
    stack = [(root, "", 0)]
    count = 0
    while stack:
        node, path, depth = stack.pop()
        count += 1
        if depth > MAX_YAML_DEPTH:
            raise SpecError(path, f"nested deeper than {MAX_YAML_DEPTH} levels (README 'Limits')")
        if count > MAX_YAML_NODES:
            raise SpecError("", f"more than {MAX_YAML_NODES} YAML nodes (aliases counted at each use; README 'Limits')")
        if isinstance(node, yaml.MappingNode):
            paths[id(node)] = path
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                stack.append((v, f"{path}.{name}" if path else str(name), depth + 1))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                stack.append((v, f"{path}[{i}]", depth + 1))
    return paths


def _check_flow_depth(text: str, source: str) -> None:
    """Refuse deeply nested flow collections (``[[[[...]]]]``) before the recursive YAML composer sees them.

    A scan of the brackets outside quotes and comments; block-style nesting is
    caught by the depth check of the composed document (or the recursion limit).
    """
    depth, quote, line = 0, "", 1
    prev = "\n"
    for c in text:
        if c == "\n":
            line += 1
            quote = ""  # comments end here; a quoted scalar over several lines is rare enough to restart
        elif quote:
            if c == quote and quote != "#":
                quote = ""
        elif c in "'\"" and prev in " \t\n[{,:":  # a quote opens a scalar only at its start
            quote = c
        elif c == "#" and prev in " \t\n":
            quote = "#"
        elif c in "[{":
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise SpecError("", f"{source} is nested deeper than {MAX_YAML_DEPTH} levels at line {line} "
                                "(README 'Limits')")
        elif c in "]}":
            depth = max(0, depth - 1)
        prev = c


def load_yaml(text: str, source: str) -> Any:
    """Parse spec text as YAML (safe tags only) with the refusals of this module.

    Parameters
    ----------
    text : str
        The YAML text.
    source : str
        What to call it in messages (a file name).

    Returns
    -------
    object
        The parsed document.

    Raises
    ------
    SpecError
        Invalid YAML (with line and column), a duplicate key, or a document too deep or too large.
    """
    global _LAST_PARSED
    if _LAST_PARSED is not None and _LAST_PARSED[0] == text:
        return copy.deepcopy(_LAST_PARSED[1])
    _check_flow_depth(text, source)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
        _LAST_PARSED = (text, data)
        return copy.deepcopy(data)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError("", f"{source} is not valid YAML{where}: {problem}") from None
    except RecursionError:
        raise SpecError("", f"{source} is nested too deeply to read (limit {MAX_YAML_DEPTH} levels)") from None
