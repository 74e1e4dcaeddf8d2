"""Specs of the stand-alone analyses: ``maglev mu`` (mu of a constant matrix) and ``maglev reduce`` (a given system).

These are small YAML files of their own, not sections of a design spec
(README "Analysing what you already have"):

``maglev mu`` reads::

    name: packard_doyle_rank_one     # optional
    matrix: [[1, "2+1j"], [0.5, -1]] # rows; an entry is a number, "a+bj" or [re, im]
    blocks: "r1,c1"                  # or a list: ["r1", "c1"] or [{kind: real_scalar, size: 1}, ...]

The block notation (:func:`parse_blocks`), one item per block of Delta, in the
order of the rows of M: ``rN`` a real scalar repeated N times (``delta I_N``),
``cN`` a complex scalar repeated N times, ``fRxC`` (or ``fN`` = ``fNxN``) a full
complex block with R rows and C columns *of Delta* (it sees C rows of M and
drives R columns of M: MATLAB's ``mussv`` convention ``[R C]``).

``maglev reduce`` reads an LTI system in any form of a design spec's
``plant`` or weights (``ss``, ``tf``, ``zpk``, ...) with an optional ``name``
and ``reduce`` section; the command line's ``--order`` and ``--method`` override it.

Only the spec is checked here (no numerics), as everywhere in :mod:`maglev_cli.spec`.
"""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator

from maglev_cli.errors import SpecError
from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.forms import LTISpec
from maglev_cli.spec.load import _first_error
from maglev_cli.spec.limits import MAX_SPEC_BYTES
from maglev_cli.spec.yaml_load import load_yaml

__all__ = ["BLOCK_NOTATION", "BlockItem", "MatrixMuSpec", "ReduceSystemSpec", "parse_analysis_spec",
           "parse_blocks", "parse_entry"]

#: Kinds of the block notation's letters.
BLOCK_NOTATION = {"r": "real_scalar", "c": "complex_scalar", "f": "complex_full"}
_ITEM = re.compile(r"^\s*([rcf])\s*(\d+)\s*(?:x\s*(\d+))?\s*$", re.I)
#: Largest matrix side of ``maglev mu`` (the bounds are dense; 400 keeps one run within seconds).
MAX_MATRIX_SIDE = 400


class BlockItem(StrictModel):
    """One block of Delta: its kind and size (``size`` for scalars, ``rows`` x ``cols`` of Delta for full blocks)."""

    kind: Literal["real_scalar", "complex_scalar", "complex_full"]
    size: int | None = Field(None, ge=1, le=MAX_MATRIX_SIDE)
    rows: int | None = Field(None, ge=1, le=MAX_MATRIX_SIDE)
    cols: int | None = Field(None, ge=1, le=MAX_MATRIX_SIDE)
    name: str = ""

    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of this block of Delta (``n_w``, ``n_z``).

        Returns
        -------
        tuple of int
            Rows and columns of the block.
        """
        if self.kind == "complex_full":
            if self.size is not None and (self.rows is None and self.cols is None):
                return self.size, self.size
            if self.rows is None or self.cols is None or self.size is not None:
                raise ValueError("a complex_full block needs rows and cols (or size for a square one)")
            return self.rows, self.cols
        if self.rows is not None or self.cols is not None:
            raise ValueError(f"a {self.kind} block is square: give size (the number of repeats), not rows/cols")
        n = self.size or 1
        return n, n


def parse_blocks(text: str | list, key_path: str = "blocks") -> list[tuple[str, int, int, str]]:
    """Block structure from the notation ``"r1,c2,f2x3"`` (or a list of such items or of mappings).

    Parameters
    ----------
    text : str or list
        Comma- or space-separated items ``rN`` / ``cN`` / ``fRxC`` / ``fN``, or a
        list whose items are such strings or mappings ``{kind, size | rows, cols, name}``.
    key_path : str
        Where the blocks came from, for messages (``blocks``, ``--blocks``).

    Returns
    -------
    list of tuple
        ``(kind, n_w, n_z, name)`` per block: rows and columns of the block of
        Delta; the name is ``r1``, ``c2``, ... by kind and position unless given.

    Raises
    ------
    SpecError
        For an unknown item, a zero size, or no blocks.
    """
    if isinstance(text, str):
        items: list[Any] = [t for t in re.split(r"[,\s;]+", text.strip()) if t]
    elif isinstance(text, list):
        items = list(text)
    else:
        raise SpecError(key_path, f"give the blocks as text like 'r1,c1,f2x2' or a list, got {type(text).__name__}")
    if not items:
        raise SpecError(key_path, "no blocks given (e.g. 'r1,c1,f2x2': real scalar, complex scalar, 2x2 full block)")
    out: list[tuple[str, int, int, str]] = []
    for i, item in enumerate(items):
        where = f"{key_path}[{i}]"
        if isinstance(item, dict):
            try:
                b = BlockItem.model_validate(item)
                rows, cols = b.shape()
            except ValidationError as exc:
                err = _first_error(exc, item)
                raise SpecError(f"{where}.{err.key_path}" if err.key_path else where, err.problem) from None
            except ValueError as exc:
                raise SpecError(where, str(exc)) from None
            kind, name = b.kind, b.name
        elif isinstance(item, str):
            m = _ITEM.match(item)
            if not m:
                raise SpecError(where, f"cannot read block {item!r}: use rN (real scalar, N repeats), cN (complex "
                                       "scalar), fRxC or fN (full complex block, R x C of Delta)")
            letter, a, b2 = m.group(1).lower(), int(m.group(2)), m.group(3)
            kind = BLOCK_NOTATION[letter]
            if b2 is not None and letter != "f":
                raise SpecError(where, f"{item!r}: only full blocks (f) have RxC; a scalar block is {letter}N")
            rows, cols = a, int(b2) if b2 is not None else a
            name = ""
        else:
            raise SpecError(where, f"a block is text like 'c1' or a mapping, got {type(item).__name__}")
        if rows < 1 or cols < 1 or rows > MAX_MATRIX_SIDE or cols > MAX_MATRIX_SIDE:
            raise SpecError(where, f"block sizes must be between 1 and {MAX_MATRIX_SIDE}, got {rows}x{cols}")
        out.append((kind, rows, cols, name or f"{'rcf'[list(BLOCK_NOTATION.values()).index(kind)]}{i + 1}"))
    return out


def parse_entry(value: Any) -> complex:
    """One matrix entry: a number, text ``"a+bj"`` (Python's complex syntax; ``i`` allowed) or ``[re, im]``.

    Parameters
    ----------
    value : number, str or list
        The entry as written.

    Returns
    -------
    complex
        The entry.

    Raises
    ------
    ValueError
        If the entry is none of these or not finite.
    """
    if isinstance(value, bool):
        raise ValueError(f"{value!r} is not a number")
    if isinstance(value, (int, float)):
        z = complex(value)
    elif isinstance(value, str):
        try:
            z = complex(value.replace(" ", "").replace("i", "j"))
        except ValueError:
            raise ValueError(f"cannot read {value!r} as a number: use 1.5, '1+2j' or [re, im]") from None
    elif isinstance(value, (list, tuple)) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        z = complex(value[0], value[1])
    else:
        raise ValueError(f"cannot read {value!r} as a number: use 1.5, '1+2j' or [re, im]")
    if z != z or abs(z.real) == float("inf") or abs(z.imag) == float("inf"):
        raise ValueError(f"{value!r} is not finite")
    return z


class MatrixMuSpec(StrictModel):
    """``maglev mu`` spec: a constant complex matrix M and the block structure of Delta."""

    name: str = "matrix"
    matrix: list[list[Any]]
    blocks: str | list[Any]
    source: str = ""

    @field_validator("matrix")
    @classmethod
    def _rows(cls, rows: list[list[Any]]) -> list[list[complex]]:
        if not rows or not rows[0]:
            raise ValueError("the matrix is empty")
        if len(rows) > MAX_MATRIX_SIDE or any(len(r) > MAX_MATRIX_SIDE for r in rows):
            raise ValueError(f"at most {MAX_MATRIX_SIDE} rows and columns")
        if any(len(r) != len(rows[0]) for r in rows):
            raise ValueError(f"rows of different lengths ({sorted({len(r) for r in rows})}); every row needs "
                             f"{len(rows[0])} entries")
        out = []
        for i, r in enumerate(rows):
            row = []
            for j, v in enumerate(r):
                try:
                    row.append(parse_entry(v))
                except ValueError as exc:
                    raise ValueError(f"row {i}, column {j}: {exc}") from None
            out.append(row)
        return out

    def structure(self) -> list[tuple[str, int, int, str]]:
        """The blocks as ``(kind, n_w, n_z, name)`` (:func:`parse_blocks`).

        Returns
        -------
        list of tuple
            One tuple per block.
        """
        return parse_blocks(self.blocks, "blocks")


class ReduceSettings(StrictModel):
    """The ``reduce`` section of a ``maglev reduce`` spec (the command line's options override it)."""

    method: Literal["balanced_truncation", "balanced_residualization", "hankel_norm"] = "balanced_truncation"
    order: int | None = Field(None, ge=1)


class ReduceSystemSpec(LTISpec):
    """``maglev reduce`` spec: one LTI system (any form of :class:`~maglev_cli.spec.forms.LTISpec`) and its reduction."""

    name: str = "system"
    reduce: ReduceSettings = Field(default_factory=ReduceSettings)


def parse_analysis_spec(text: str, model: type[StrictModel], source: str = "<spec>") -> StrictModel:
    """Validate the YAML text of a stand-alone analysis spec into ``model``.

    Parameters
    ----------
    text : str
        The YAML text.
    model : type
        :class:`MatrixMuSpec` or :class:`ReduceSystemSpec`.
    source : str
        The file name, for messages.

    Returns
    -------
    StrictModel
        The validated spec.

    Raises
    ------
    SpecError
        For bad YAML or a schema violation (the key path named).
    """
    if not text.strip():
        raise SpecError("", f"{source} is empty")
    if len(text) > MAX_SPEC_BYTES:
        raise SpecError("", f"{source} is larger than {MAX_SPEC_BYTES} bytes (README 'Limits')")
    data = load_yaml(text, source)
    if not isinstance(data, dict):
        raise SpecError("", f"{source} must be a YAML mapping at the top level, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise _first_error(exc, data) from None
