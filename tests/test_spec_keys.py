"""The key table: unknown keys refused before pydantic, with the full validation's key path.

The table (maglev_cli/spec/key_table.py) is generated from the pydantic models;
these tests check that it is current, that its walk names the same key path as
the full validation for an unknown key put at every mapping of the paper specs,
and that the CLI's first check does not import the schema.
"""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from maglev_cli.errors import SpecError
from maglev_cli.spec import key_table
from maglev_cli.spec.key_table_build import build_table, render
from maglev_cli.spec.keys import spec_sources_sha256, unknown_key_error, unknown_keys
from maglev_cli.spec.load import _validate

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "specs").glob("*.yaml"))


def test_committed_table_is_current():
    """`make keys` has been run after the last change of a spec model."""
    assert key_table.SOURCES_SHA256 == spec_sources_sha256(), "run `make keys` (spec models changed)"
    assert key_table.TABLE == build_table()
    assert (ROOT / "maglev_cli" / "spec" / "key_table.py").read_text(encoding="utf-8") == render()


def _mappings(node, path=()):
    """Every mapping of the data with its location (keys and list indices)."""
    if isinstance(node, dict):
        yield path, node
        for k, v in node.items():
            yield from _mappings(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _mappings(v, path + (i,))


def _at(data, path):
    for p in path:
        data = data[p]
    return data


@pytest.mark.parametrize("spec_file", SPECS, ids=lambda p: p.stem)
def test_unknown_key_everywhere_matches_full_validation(spec_file):
    """An unknown key at any mapping: the table's walk names the key path pydantic's error names."""
    data = yaml.safe_load(spec_file.read_text(encoding="utf-8"))
    assert unknown_keys(data) == []
    checked = 0
    for path, _ in _mappings(data):
        trial = copy.deepcopy(data)
        _at(trial, path)["zz_typo"] = 1
        fast = unknown_key_error(trial)
        try:
            _validate(trial)
        except SpecError as exc:
            full = exc
        else:  # a mapping of names (systems, designs, parameters): a new name, not an unknown key
            assert fast is None, (path, str(fast))
            continue
        if fast is None:
            # The walk does not descend into a value whose model it cannot tell (an untagged union):
            # the full validation still refuses it.
            continue
        assert fast.key_path == full.key_path, (path, str(fast), str(full))
        assert "unknown key" in str(fast) and "unknown key" in str(full)
        checked += 1
    assert checked >= 10  # the walk reaches the sections, designs and their sub-sections


def test_every_unknown_key_is_listed():
    data = yaml.safe_load((ROOT / "specs" / "beam.yaml").read_text(encoding="utf-8"))
    data["zz_a"] = 1
    first_design = next(iter(data["designs"]))
    data["designs"][first_design]["zz_b"] = 2
    err = unknown_key_error(data)
    assert err is not None and err.key_path == next(p for p in unknown_keys(data))
    assert "1 more unknown key" in str(err)


def test_stale_table_is_not_trusted(monkeypatch):
    """After a model edit without `make keys`, the walk steps aside (no false refusal)."""
    monkeypatch.setattr(key_table, "SOURCES_SHA256", "0" * 64)
    assert unknown_keys({"name": "x", "zz_typo": 1}) is None


def test_cli_refuses_unknown_key_without_the_schema(tmp_path):
    """The CLI's first check loads neither the pydantic models nor the numerical stack."""
    spec = tmp_path / "typo.yaml"
    spec.write_text((ROOT / "specs" / "beam.yaml").read_text(encoding="utf-8") + "\nzz_typo: 1\n",
                    encoding="utf-8")
    code = (
        "import sys\n"
        "from maglev_cli.spec.keys import quick_check_file\n"
        "from maglev_cli.errors import SpecError\n"
        f"try:\n    quick_check_file({str(spec)!r})\nexcept SpecError as e:\n    print(e)\n"
        "print(sorted(m for m in ('maglev_cli.spec.root', 'pydantic', 'numpy', 'control') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "zz_typo: unknown key" in out
    assert out.strip().endswith("[]")
    res = subprocess.run([sys.executable, "-m", "maglev_cli.cli", "design", str(spec), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "zz_typo: unknown key" in res.stderr
    assert not (tmp_path / "o").exists()
