"""Unknown keys found before pydantic is imported: the fast refusal of a misspelt spec.

A spec with a misspelt key is the most common bad input, and the schema
(pydantic: 0.34-0.39 s to import and build its models here, measured under load) is not needed to
see it: :data:`maglev_cli.spec.key_table.TABLE` lists the keys of every spec
section, generated from the pydantic models by
:mod:`maglev_cli.spec.key_table_build` (``make keys``). This module walks the
YAML data along that table and reports the first unknown key with the same key
path and message as the full validation (:mod:`maglev_cli.spec.load`), so
``maglev design`` refuses it in 0.24-0.29 s of CPU (``bench/startup.py``).

The table is trusted only while it matches the spec sources it was generated
from (:data:`~maglev_cli.spec.key_table.SOURCES_SHA256`, compared with the
sources on disk): after an edit of a spec model without regeneration, the fast
check is skipped and the full validation alone decides (never a false
refusal); ``tests/test_spec_keys.py`` fails until the table is regenerated.
Where the table cannot tell which model a value is meant for (a union of
several models without a tag), the walk does not descend.

Imports only the standard library, :mod:`maglev_cli.errors` and the YAML
loader: no pydantic, no numerics.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from maglev_cli.errors import SpecError
from maglev_cli.spec import key_table  # the generated data module of this package
from maglev_cli.spec.limits import MAX_SPEC_BYTES
from maglev_cli.spec.yaml_load import load_yaml

#: The message of an unknown key (the full validation in :mod:`maglev_cli.spec.load` uses the same).
UNKNOWN_KEY = "unknown key (check the spelling; see README 'Spec format')"

#: Spec modules that define no keys: this module, the generator, the table itself, loading and limits.
_NOT_SCHEMA = frozenset({"__init__.py", "keys.py", "key_table.py", "key_table_build.py", "load.py",
                         "yaml_load.py", "limits.py"})


def key_text(key: Any) -> str:
    """A key as it appears in a key path: as written, or quoted when it holds control characters or spaces.

    Parameters
    ----------
    key : object
        A mapping key of the spec data.

    Returns
    -------
    str
        The key's text in a dotted key path.
    """
    text = str(key)
    return text if text and text.isprintable() and not any(c.isspace() for c in text) else repr(text)


def spec_sources_sha256() -> str:
    """SHA-256 over the spec package's schema sources (file names and text, sorted by name).

    Returns
    -------
    str
        Hex digest; the generated table records the digest it was made from.
    """
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        if path.name in _NOT_SCHEMA:
            continue
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _join(path: str, key: Any) -> str:
    return key_text(key) if not path else f"{path}.{key_text(key)}"


def _walk(node: Any, desc: Any, table: dict, path: str) -> list[str]:
    """Key paths of unknown keys under ``node`` described by ``desc`` (document order)."""
    if desc is None:
        return []
    kind = desc[0]
    if kind == "model":
        if not isinstance(node, dict):
            return []
        fields = table[desc[1]]
        found = []
        for key, value in node.items():
            if key not in fields:
                found.append(_join(path, key))
            else:
                found += _walk(value, fields[key], table, _join(path, key))
        return found
    if kind == "dict":
        if not isinstance(node, dict):
            return []
        return [p for key, value in node.items() for p in _walk(value, desc[1], table, _join(path, key))]
    if kind == "list":
        if not isinstance(node, list):
            return []
        return [p for i, value in enumerate(node) for p in _walk(value, desc[1], table, f"{path}[{i}]")]
    if kind == "tagged":  # a discriminated union: the tag's value picks the model
        if not isinstance(node, dict):
            return []
        tag, choices = desc[1], desc[2]
        chosen = choices.get(node.get(tag)) if isinstance(node.get(tag), str) else None
        return [] if chosen is None else _walk(node, ("model", chosen), table, path)
    if kind == "any":  # a plain union: descend only where one member fits the value's kind
        if isinstance(node, dict):
            fits = [d for d in desc[1] if d is not None and d[0] in ("model", "dict", "tagged")]
        elif isinstance(node, list):
            fits = [d for d in desc[1] if d is not None and d[0] == "list"]
        else:
            fits = []
        return _walk(node, fits[0], table, path) if len(fits) == 1 else []
    return []


def unknown_keys(data: Any) -> list[str] | None:
    """Key paths of every unknown key of the spec data, in document order.

    Parameters
    ----------
    data : object
        The spec as loaded from YAML (a mapping for a valid spec).

    Returns
    -------
    list of str or None
        The key paths (empty when every key is known); None when the table does
        not match the spec sources (the full validation then decides).
    """
    if key_table.SOURCES_SHA256 != spec_sources_sha256():
        return None
    return _walk(data, ("model", key_table.ROOT), key_table.TABLE, "")


def unknown_key_error(data: Any) -> SpecError | None:
    """The SpecError of the first unknown key of the spec data, or None.

    Parameters
    ----------
    data : object
        The spec as loaded from YAML.

    Returns
    -------
    SpecError or None
        Naming the first unknown key (and how many more there are); None when
        every key is known or the table is out of date.
    """
    found = unknown_keys(data)
    if not found:
        return None
    more = len(found) - 1
    suffix = f" (and {more} more unknown key{'s' if more > 1 else ''}: {', '.join(found[1:4])}" \
             f"{', ...' if more > 3 else ''})" if more else ""
    return SpecError(found[0], UNKNOWN_KEY + suffix)


def quick_check_file(path: str | Path) -> None:
    """Refuse a spec file with an unknown key without importing pydantic (the CLI's first check).

    Only YAML errors and unknown keys are reported here; anything else (a
    missing file, a wrong value) is left to :func:`maglev_cli.spec.load.load_spec`,
    which reports it in full.

    Parameters
    ----------
    path : str or Path
        The spec file.

    Returns
    -------
    None

    Raises
    ------
    SpecError
        For invalid YAML or an unknown key.
    """
    path = Path(path)
    try:
        if not path.is_file() or path.stat().st_size > MAX_SPEC_BYTES:
            return
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return
    if not text.strip() or "\0" in text:
        return
    err = unknown_key_error(load_yaml(text, str(path)))
    if err is not None:
        raise err
