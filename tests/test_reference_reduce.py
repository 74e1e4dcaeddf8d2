"""Reference controllers of a design spec may be reduced (``references.<r>.reduce``), like designs (issue 16 item 5).

Checked: the reduced controller is stored as the reference's ``reduced`` level with its Hankel singular values,
verification and margins; ``discretize`` takes it; it stays within the a-priori bound 2 sum(discarded hsv) of the
given controller (Enns 1984, Glover 1984), evaluated here with python-control's own frequency response.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maglev_cli.artifacts.read import read_result
from maglev_cli.errors import SpecError
from maglev_cli.pipeline.analyze import analyze_source
from maglev_cli.pipeline.report import write_report

ROOT = Path(__file__).resolve().parents[1]


def _spec(tmp_path: Path, reduce_line: str = "    reduce: {method: balanced_truncation, order: 7}\n") -> Path:
    text = (ROOT / "tests" / "data" / "beam_small.yaml").read_text()
    text = text.replace("    discretize: {dt: 61.0e-6}\n    zpk:", reduce_line + "    discretize: {dt: 61.0e-6}\n    zpk:")
    text = text[: text.index("designs:")] + text[text.index("references:"):]
    path = tmp_path / "refred.yaml"
    path.write_text(text.replace("name: beam_small", "name: refred"))
    return path


def test_reference_reduced_stored_verified_and_discretized(tmp_path):
    rows, path = analyze_source(_spec(tmp_path), None, lambda _line: None, tmp_path / "out")
    assert [r["name"] for r in rows] == ["K1", "K1 (reduced, 7 states)", "K1 (discrete, 61 us)"]
    data = read_result(path)
    k1 = data.references[0]
    full, red = k1.controllers["full"], k1.controllers["reduced"]
    assert full.n_states == 9 and red.n_states == 7 and k1.reference_discrete.n_states == 7
    assert k1.hsv is not None and k1.hsv.size == 9
    assert set(k1.verification) == {"full", "reduced", "discrete"}
    assert set(k1.margins) == {"full", "reduced", "discrete"} and k1.margins["reduced"].closed_loop_stable
    bound = 2 * float(np.sum(k1.hsv[7:]))
    w = np.logspace(-2, 5, 400)
    Kf, Kr = full.to_state_space(), red.to_state_space()
    err = np.abs(np.squeeze(Kf(1j * w)) - np.squeeze(Kr(1j * w)))
    assert np.max(err) <= bound * (1 + 1e-6)
    html = Path(write_report(path, tmp_path / "report.html")).read_text(encoding="utf-8")
    assert "Reference K1" in html and "Hankel singular values of K1" in html


def test_reference_reduce_part_is_refused(tmp_path):
    spec = _spec(tmp_path, "    reduce: {method: balanced_truncation, order: 7, part: implemented}\n")
    with pytest.raises(SpecError) as e:
        analyze_source(spec, None, lambda _line: None, tmp_path / "out")
    assert e.value.key_path.startswith("references.K1.reduce")
