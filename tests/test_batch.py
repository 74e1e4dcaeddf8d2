"""Batches of specs: exit codes, the stored verdict, the summary JSON and the JUnit file agree; --jobs 2 = serial.

tests/data/beam_small.yaml has one design that misses robust performance (hinf, mu 1.2) and one that meets it
(dk, mu 0.91), so it exits 3; ``--only dk`` exits 0.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglev_cli import artifacts
from maglev_cli.cli import app
from maglev_cli.pipeline.batch import worst_exit_code

SMALL = Path(__file__).parent / "data" / "beam_small.yaml"
runner = CliRunner()


def _variant(tmp_path: Path, name: str, extra: str = "", replace: tuple[str, str] | None = None) -> Path:
    text = SMALL.read_text().replace("name: beam_small", f"name: {name}")
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text + extra)
    return path


@pytest.fixture(scope="module")
def serial_batch(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial")
    a = _variant(tmp, "small_a")
    b = _variant(tmp, "small_b", replace=("max_iterations: 2", "max_iterations: 1"))
    out = tmp / "out"
    result = runner.invoke(app, ["design", str(a), str(b), "--out", str(out), "--summary", str(tmp / "s.json"),
                                 "--junit", str(tmp / "j.xml")])
    return tmp, (a, b), out, result


def test_exit_code_verdict_summary_and_junit_agree(serial_batch):
    tmp, specs, out, result = serial_batch
    assert result.exit_code == 3, result.output
    summary = json.loads((tmp / "s.json").read_text())
    assert summary["schema"] == "maglev-batch-summary/1" and summary["exit_code"] == 3
    junit = ET.parse(tmp / "j.xml").getroot()
    n_cases = n_failures = 0
    for entry in summary["specs"]:
        assert entry["status"] == "requirements_not_met" and entry["exit_code"] == 3
        stored = artifacts.read_result(entry["h5"])
        suite = junit.find(f"testsuite[@name='{entry['name']}']")
        for d in entry["designs"]:
            verdict = stored.design(d["name"]).verdict
            assert verdict.passed == d["passed"]
            assert len(verdict.entries) == len(d["requirements"])
            for stored_e, json_e in zip(verdict.entries, d["requirements"]):
                assert stored_e["passed"] == json_e["passed"]
                assert stored_e["value"] == pytest.approx(json_e["value"], rel=1e-12)
            cases = suite.findall(f"testcase[@classname='{entry['name']}.{d['name']}']")
            assert len(cases) == len(d["requirements"])
            assert sum(c.find("failure") is not None for c in cases) == verdict.n_failed
            n_cases += len(cases)
            n_failures += verdict.n_failed
        rp = {r["level"]: r for r in entry["designs"][0]["requirements"] if r["requirement"] == "robust_performance"}
        assert rp["full"]["value"] == pytest.approx(entry["designs"][0]["verification"]["full"]["mu_upper"])
    assert int(junit.get("tests")) == n_cases and int(junit.get("failures")) == n_failures > 0
    assert "FAIL" in result.output and "robust performance not met" in result.output


def test_only_a_design_that_meets_everything_exits_0(tmp_path):
    spec = _variant(tmp_path, "small_dk")
    result = runner.invoke(app, ["design", str(spec), "--out", str(tmp_path / "o"), "--only", "dk", "--quiet",
                                 "--summary", str(tmp_path / "s.json")])
    assert result.exit_code == 0, result.output
    assert "small_dk: dk: met" in result.output and "[plant]" not in result.output  # --quiet: no progress
    summary = json.loads((tmp_path / "s.json").read_text())
    assert [d["name"] for d in summary["specs"][0]["designs"]] == ["dk"]
    assert summary["specs"][0]["skipped_designs"] == ["hinf"]
    assert artifacts.read_result(tmp_path / "o" / "small_dk" / "small_dk.h5").design("dk").verdict.passed


def test_bad_spec_does_not_stop_the_others_and_the_worst_code_wins(tmp_path):
    bad = _variant(tmp_path, "small_bad", replace=("first_gamma: 1.3", "first_gamma: -1.3"))
    # gamma below the optimum (about 1.2 here): the Riccati synthesis has no admissible controller.
    numerical = _variant(tmp_path, "small_num", replace=("method: hinf_riccati", "method: hinf_riccati\n    gamma: 0.5"))
    good = _variant(tmp_path, "small_good")
    out = tmp_path / "o"
    result = runner.invoke(app, ["design", str(bad), str(numerical), str(good), "--out", str(out), "--skip", "dk",
                                 "--summary", str(tmp_path / "s.json"), "--junit", str(tmp_path / "j.xml")])
    assert result.exit_code == 2, result.output
    summary = json.loads((tmp_path / "s.json").read_text())
    status = {s["path"]: (s["status"], s["exit_code"]) for s in summary["specs"]}
    assert status[str(bad)] == ("bad_spec", 2)
    assert status[str(numerical)] == ("numerical_failure", 1)
    assert status[str(good)] == ("requirements_not_met", 3)  # hinf alone: mu 1.2 > 1
    assert (out / "small_good" / "small_good.h5").is_file()
    num = next(s for s in summary["specs"] if s["path"] == str(numerical))
    assert "hinf" in num["error"] and num["designs"] == []  # the one design failed; the run is stored with it
    assert "designs.dk.first_gamma" in next(s["error"] for s in summary["specs"] if s["path"] == str(bad))
    junit = ET.parse(tmp_path / "j.xml").getroot()
    assert int(junit.get("errors")) == 2
    # Without the bad spec the numerical failure is the worst.
    again = runner.invoke(app, ["design", str(numerical), str(good), "--out", str(out), "--skip", "dk", "-q"])
    assert again.exit_code == 1, again.output


def test_worst_exit_code_order():
    assert worst_exit_code([0, 3, 0]) == 3
    assert worst_exit_code([3, 1]) == 1
    assert worst_exit_code([1, 2, 3]) == 2
    assert worst_exit_code([]) == 0


def test_unknown_only_name_and_duplicate_spec_names_are_bad_arguments(tmp_path):
    spec = _variant(tmp_path, "small_x")
    result = runner.invoke(app, ["design", str(spec), "--out", str(tmp_path / "o"), "--only", "nope"])
    assert result.exit_code == 2 and "--only" in result.output and not (tmp_path / "o").exists()
    twin = tmp_path / "twin.yaml"
    twin.write_text(spec.read_text())
    result = runner.invoke(app, ["design", str(spec), str(twin), "--out", str(tmp_path / "o2"), "--only", "dk", "-q"])
    assert result.exit_code == 2 and "also the name of" in result.output


def _numbers(summary: dict) -> dict:
    out = {}
    for s in summary["specs"]:
        for d in s["designs"]:
            out[(s["name"], d["name"], "gamma")] = d["gamma"]
            for level, v in d["verification"].items():
                for k in ("mu_upper", "mu_lower"):
                    out[(s["name"], d["name"], level, k)] = v[k]
            for r in d["requirements"]:
                out[(s["name"], d["name"], r["requirement"], r["level"], r["case"], r["metric"])] = r["value"]
    return out


def test_jobs_2_gives_the_serial_numbers(serial_batch):
    tmp, (a, b), _, first = serial_batch
    out = tmp / "out_parallel"
    result = runner.invoke(app, ["design", str(a), str(b), "--out", str(out), "--jobs", "2",
                                 "--summary", str(tmp / "s2.json"), "--junit", str(tmp / "j2.xml")])
    assert result.exit_code == first.exit_code == 3, result.output
    serial = _numbers(json.loads((tmp / "s.json").read_text()))
    parallel = json.loads((tmp / "s2.json").read_text())
    assert parallel["workers"] == 2
    par = _numbers(parallel)
    assert serial.keys() == par.keys() and len(serial) > 10
    for key, value in serial.items():
        if value is None:
            assert par[key] is None, key
        else:
            assert math.isclose(par[key], value, rel_tol=1e-10, abs_tol=1e-300), (key, value, par[key])
    assert (out / "small_a" / "report.html").is_file() and (out / "small_b" / "small_b.h5").is_file()


def test_designs_of_one_spec_run_in_parallel_with_the_serial_numbers(serial_batch):
    """One spec, --jobs 2: its two designs go to the two workers; the numbers are the serial run's."""
    tmp, (a, _), _, _ = serial_batch
    out = tmp / "out_designs"
    result = runner.invoke(app, ["design", str(a), "--out", str(out), "--jobs", "2", "--summary", str(tmp / "s3.json")])
    assert result.exit_code == 3, result.output
    assert "2 designs on 2 local processes" in result.output
    serial = {k: v for k, v in _numbers(json.loads((tmp / "s.json").read_text())).items() if "small_a" in k}
    par = _numbers(json.loads((tmp / "s3.json").read_text()))
    assert serial.keys() == par.keys() and len(serial) > 5
    for key, value in serial.items():
        if value is None:
            assert par[key] is None, key
        else:
            assert math.isclose(par[key], value, rel_tol=1e-10, abs_tol=1e-300), (key, value, par[key])
    assert (out / "small_a" / "small_a.h5").is_file()
