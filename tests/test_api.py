"""The README's Python API example runs as written (maglev_cli/api.py)."""

import re
from pathlib import Path

import pytest

from maglev_cli import api
from maglev_cli.errors import SpecError

ROOT = Path(__file__).resolve().parents[1]


def test_readme_api_example_runs(monkeypatch, capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- api-example -->\n```python\n(.*?)```", text, re.S)
    assert m, "README has no api-example block"
    monkeypatch.chdir(ROOT)
    exec(compile(m.group(1), "README.md api-example", "exec"), {})
    out = capsys.readouterr().out
    assert "states, mu peak" in out and "dk: mu peak" in out and "% of the modelled uncertainty" in out


def test_run_design_unknown_name_names_the_key():
    spec = api.load(ROOT / "tests" / "data" / "beam_small.yaml")
    with pytest.raises(SpecError) as err:
        api.run_design(spec, "nope")
    assert "designs" in str(err.value) and "hinf" in str(err.value)


def test_open_result_missing_file_is_a_spec_error(tmp_path):
    with pytest.raises(SpecError):
        api.open_result(tmp_path / "none.h5")
