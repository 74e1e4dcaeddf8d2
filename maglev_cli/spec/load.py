"""Loading a spec: YAML text or file -> validated :class:`~maglev_cli.spec.root.Spec`, or one :class:`SpecError`.

Every validation error becomes one :class:`~maglev_cli.errors.SpecError` whose
message names the dotted key path (``designs.dk.gamma``) and the problem; the
key path is recovered from pydantic's error location by walking the input data
(:func:`_key_path`).
"""

from __future__ import annotations

import copy
import hashlib
import re
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from maglev_cli.errors import SpecError
from maglev_cli.spec.designs import DESIGN_SETTINGS
from maglev_cli.spec.keys import UNKNOWN_KEY, key_text, unknown_key_error
from maglev_cli.spec.limits import MAX_SPEC_BYTES
from maglev_cli.spec.root import Spec
from maglev_cli.spec.sizes import check_static_sizes
from maglev_cli.spec.yaml_load import load_yaml

# Tags pydantic puts into an error location that are not keys of the spec: the discriminator of the
# design union (every method name) and the members of plain unions such as ``float | list[...]``
# (tags that are not identifiers, like ``list[float]``, are told apart without this list).
_TAGS = frozenset(DESIGN_SETTINGS) | {"float", "int", "str", "list", "dict", "bool"}


def _key_path(loc: tuple, data: Any) -> str:
    """Dotted key path of a pydantic error location.

    pydantic inserts union-member and discriminator tags (``float``,
    ``dk_iteration``) into the location; walking the input data along the
    location tells real keys from tags.
    """
    parts: list[str] = []
    node = data
    for item in loc:
        if isinstance(item, int) and isinstance(node, list) and 0 <= item < len(node):
            parts.append(f"[{item}]")
            node = node[item]
        elif isinstance(node, dict) and item in node:
            parts.append(("." if parts else "") + key_text(item))
            node = node[item]
        elif isinstance(node, dict) and (
            not parts or (isinstance(item, str) and item.isidentifier() and item not in _TAGS)
        ):
            # A missing or unknown key: part of the path, but nothing to walk into.
            parts.append(("." if parts else "") + key_text(item))
            node = None
        # anything else is a union/discriminator tag
    return "".join(parts)


def _error_path(err: dict, data: Any) -> str:
    """Dotted key path of one pydantic error; a bad or missing discriminator names its own key (``method``)."""
    loc = tuple(err["loc"])
    if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        loc += (str(err["ctx"]["discriminator"]).strip("'"),)
    return _key_path(loc, data)


def _first_error(exc: ValidationError, data: Any) -> SpecError:
    """One SpecError for the first error's key path, with every problem reported at that path."""
    errors = exc.errors()
    loc = _error_path(errors[0], data)
    same = [e for e in errors if _error_path(e, data) == loc]

    def message(err) -> str:
        if err["type"] == "missing":
            return "required key is missing"
        if err["type"] == "extra_forbidden":
            return UNKNOWN_KEY
        return err["msg"].removeprefix("Value error, ")

    msg = " or ".join(dict.fromkeys(message(e) for e in same))
    # Whole-spec checks say "key.path: problem"; lift the path out of the message.
    lifted = re.match(r"^([A-Za-z_][\w.\[\]]*): (.+)$", msg, re.S)
    if lifted and not loc:
        loc, msg = lifted.group(1), lifted.group(2)
    extra = len(errors) - len(same)
    if extra:
        msg += f" (and {extra} more problem{'s' if extra > 1 else ''})"
    return SpecError(loc, msg)


def parse_spec(text: str, source: str = "<spec>") -> Spec:
    """Validate spec text (YAML) into a :class:`Spec`.

    Only the spec is checked here (no numerics: numpy and python-control are
    not imported); checks that need a built model happen in :mod:`maglev_cli.model`.

    Parameters
    ----------
    text : str
        The spec as YAML text.
    source : str, optional
        What to call the text in messages (a file name).

    Returns
    -------
    Spec
        The validated spec.

    Raises
    ------
    SpecError
        For invalid YAML, a non-mapping document, or any schema violation; its
        ``key_path`` names the offending key.
    """
    if not text.strip():
        raise SpecError("", f"{source} is empty")
    if len(text) > MAX_SPEC_BYTES:
        raise SpecError("", f"{source} is larger than {MAX_SPEC_BYTES} bytes (README 'Limits')")
    if "\0" in text:
        raise SpecError("", f"{source} contains a NUL character")
    data = load_yaml(text, source)
    if not isinstance(data, dict):
        raise SpecError("", f"{source} must be a YAML mapping at the top level, got {type(data).__name__}")
    unknown = unknown_key_error(data)  # the key table's walk: every unknown key, in document order
    if unknown is not None:
        raise unknown
    spec = _validate(data)
    _check_sweep_runs(spec, data)
    check_static_sizes(spec)  # lengths against the plant and the blocks, where the spec alone gives them
    return spec


def _validate(data: dict) -> Spec:
    try:
        return Spec.model_validate(data)
    except ValidationError as exc:
        raise _first_error(exc, data) from None
    except RecursionError:
        raise SpecError("", "the spec is nested too deeply to validate") from None


def _sweep_node(data: Any, path: str, where: str) -> tuple[Any, str | int]:
    """The container holding the value at dotted ``path`` of the spec data, and its key there."""
    node = data
    parts = path.split(".")
    for i, part in enumerate(parts):
        key: str | int = part
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            key = int(part)
        elif not (isinstance(node, dict) and part in node):
            raise SpecError(where, f"{path!r} does not name a value of the spec (no {part!r})")
        if i == len(parts) - 1:
            return node, key
        node = node[key]
    raise SpecError(where, "empty path")  # pragma: no cover - split never returns []


def _check_sweep_runs(spec: Spec, data: dict) -> None:
    """Validate every value of every sweep before any numerics: each changed spec must validate.

    Each value is put in alone (the one-at-a-time runs exactly; for ``grid`` each
    value on its own, not every combination); the number of runs is bounded by
    ``max_runs`` in :class:`~maglev_cli.spec.sections.SweepSpec`.
    """
    for name, sweep in spec.sweeps.items():
        for path, values in sweep.parameters.items():
            where = f"sweeps.{name}.parameters.{path}"
            node, key = _sweep_node(data, path, where)
            base = node[key]
            if isinstance(base, bool) or not isinstance(base, (int, float)):
                raise SpecError(where, f"{path!r} holds {type(base).__name__} {base!r}; a sweep varies numbers only")
            for value in dict.fromkeys(values):
                trial = copy.deepcopy(data)
                tnode, tkey = _sweep_node(trial, path, where)
                tnode[tkey] = float(value)
                try:
                    Spec.model_validate(trial)
                except ValidationError as exc:
                    err = _first_error(exc, trial)
                    raise SpecError(where, f"the run with {value!r} is invalid: {err}") from None


def load_spec(path: str | Path) -> tuple[Spec, str]:
    """Read and validate a spec file.

    Parameters
    ----------
    path : str or Path
        The spec file (YAML, UTF-8).

    Returns
    -------
    spec : Spec
        The validated spec.
    text : str
        The file's text, as stored in the result file.

    Raises
    ------
    SpecError
        If the file is missing or unreadable, or the spec is invalid (see :func:`parse_spec`).
    """
    path = Path(path)
    if not path.exists():
        raise SpecError("", f"spec file {path} does not exist")
    if not path.is_file():
        raise SpecError("", f"{path} is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError("", f"cannot read {path}: {exc}") from None
    return parse_spec(text, str(path)), text


def spec_sha256(text: str) -> str:
    """SHA-256 of the spec text as run.

    Parameters
    ----------
    text : str
        The spec text.

    Returns
    -------
    str
        The hex digest of its UTF-8 encoding.
    """
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
