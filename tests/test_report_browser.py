"""The report in a real browser (headless Chromium, Debian package ``chromium``), and mu recomputed from the file.

The browser test renders a report written by the pipeline, fails on a JavaScript/page error reported on
the console or on an image that did not decode (naturalWidth 0), and checks every figure the sections
promise is there. Skips, saying why, where no Chromium is installed.
"""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from maglev_cli.artifacts.read import read_result
from maglev_cli.mu import mu_bounds
from maglev_cli.pipeline.run import run_design_file
from maglev_cli.systems import frequency_response, lower_lft

ROOT = Path(__file__).resolve().parents[1]
SMALL_SPEC = ROOT / "tests" / "data" / "beam_small.yaml"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("browser")
    return run_design_file(SMALL_SPEC, out)


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


CHECK_SCRIPT = """
<script>
window.addEventListener('error', e => console.error('PAGE ERROR ' + e.message));
window.addEventListener('load', () => {
  const imgs = Array.from(document.images);
  const broken = imgs.filter(i => !i.complete || i.naturalWidth === 0).length;
  // a table wider than the page must scroll inside its own box, never widen the page
  const page = document.documentElement;
  const overflow = Math.max(0, page.scrollWidth - page.clientWidth);
  const loose = Array.from(document.querySelectorAll('table')).filter(t => {
    const box = t.parentElement.getBoundingClientRect(), r = t.getBoundingClientRect();
    return r.right > box.right + 1 && getComputedStyle(t.parentElement).overflowX === 'visible';
  }).length;
  document.title = 'IMAGES ' + imgs.length + ' BROKEN ' + broken + ' OVERFLOW ' + overflow + ' LOOSE ' + loose;
  document.body.setAttribute('data-checked', document.title);
});
</script>
"""


def _render(report_path: Path, tmp_path: Path) -> tuple[str, int, int]:
    """The report in headless Chromium at 1280 px: (html, images, broken); fails on a page error or overflow."""
    browser = _chromium()
    if browser is None:
        pytest.skip("no Chromium on this machine (Debian package 'chromium'; the Makefile installs it for CI)")
    html = Path(report_path).read_text(encoding="utf-8")
    # The same page with a checker appended: counts the images the browser decoded.
    probe = tmp_path / "probe.html"
    probe.write_text(html.replace("</body>", CHECK_SCRIPT + "</body>"), encoding="utf-8")
    proc = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
         "--window-size=1280,1000", "--virtual-time-budget=5000", "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    page_errors = [line for line in proc.stderr.splitlines() if "PAGE ERROR" in line or "Uncaught" in line]
    assert page_errors == []
    m = re.search(r'data-checked="IMAGES (\d+) BROKEN (\d+) OVERFLOW (\d+) LOOSE (\d+)"', proc.stdout)
    assert m, "the checker did not run: " + proc.stdout[:500]
    n_images, n_broken, overflow, loose = (int(g) for g in m.groups())
    assert overflow == 0, f"the page scrolls sideways by {overflow} px (a table or figure wider than the page)"
    assert loose == 0, f"{loose} tables run past their box without a scroll container"
    return html, n_images, n_broken


def test_report_renders_in_chromium(small_run, tmp_path):
    html, n_images, n_broken = _render(small_run.report_path, tmp_path)
    assert n_broken == 0
    # beam_small: hinf (mu, margins-free figures: controller, 1 time-response case, Hankel) and dk (iterations,
    # D scalings, mu, controller, time response), reference K1 (mu, controller), loop functions.
    expected = {"mu bounds of hinf", "mu bounds of dk", "mu per iteration of dk", "D scalings of dk",
                "controller Bode plot of hinf", "controller Bode plot of dk", "Hankel singular values of hinf",
                "loop functions", "mu bounds of K1"}
    alts = set(re.findall(r'<img [^>]*alt="([^"]+)"', html))
    assert expected <= alts, expected - alts
    assert n_images == len(re.findall(r"<img ", html))
    # Crisp: every PNG is shown at half its pixel size.
    for w in re.findall(r'<img [^>]*width="(\d+)"', html):
        assert int(w) > 0
    assert "Stability margins" in html


def test_mu_recomputed_from_the_file_alone(small_run):
    """/generalized_plant and a stored controller give the stored mu bounds again, with nothing but the file."""
    data = read_result(small_run.h5_path)
    gp = data.generalized_plant
    assert gp is not None and gp.structure is not None
    assert [b.name for b in gp.structure.blocks] == ["Delta_add", "Delta_perf"]
    assert set(gp.weights) == {"W_add_l", "W_add_r", "W_perf_l", "W_perf_r"}
    for design in data.designs:
        ver = design.verification["full"]
        K = design.controllers["full"].to_state_space()
        M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), ver.omega)
        M = M[: gp.structure.n_z, : gp.structure.n_w]
        again = mu_bounds(M, gp.structure)
        np.testing.assert_allclose(again.upper, ver.curves["mu_upper"], rtol=1e-5)
        np.testing.assert_allclose(np.max(again.lower), ver.attrs["mu_lower_peak"], rtol=1e-4)


def test_margins_and_dscales_stored(small_run):
    data = read_result(small_run.h5_path)
    dk = data.design("dk")
    assert dk.iterations[0].dscales is None  # k = 1: D = I
    d = dk.iterations[1].dscales
    assert d is not None and d.data.shape == d.fit.shape == (2, d.omega.size)
    np.testing.assert_allclose(d.data[-1], 1.0)  # normalized by the last block's
    m = dk.margins["full"]
    assert m.closed_loop_stable and {lm.point for lm in m.loops} == {"input", "output"}
    # a SISO loop: the same loop at the input and the output, and simultaneous = loop at a time
    by_point = {lm.point: lm for lm in m.loops}
    assert by_point["input"].disk_alpha == pytest.approx(by_point["output"].disk_alpha, rel=1e-6)
    assert m.simultaneous[0].alpha_lower == pytest.approx(by_point["input"].disk_alpha, rel=1e-4)


def test_margins_of_discrete_controllers_and_references_stored(small_run):
    """Discrete controllers (ZOH plant, z = exp(j w dt)) and references get margins like the designs' full level."""
    data = read_result(small_run.h5_path)
    hinf = data.design("hinf")
    assert {"full", "reduced", "discrete"} <= set(hinf.margins)
    ref = [r for r in data.references if r.name == "K1"][0]
    assert set(ref.margins) == {"full", "discrete"}
    for owner in (hinf, ref):
        full, disc = owner.margins["full"], owner.margins["discrete"]
        assert full.closed_loop_stable and disc.closed_loop_stable
        dt = (owner.controllers.get("discrete") or owner.reference_discrete).dt
        for lf, ld in zip(full.loops, disc.loops):
            assert ld.disk_omega < np.pi / dt
            # sampling at 61-80 us, far above the loop's crossover: the margins move by a few percent at most
            assert ld.disk_alpha == pytest.approx(lf.disk_alpha, rel=0.1)
    html = Path(small_run.report_path).read_text(encoding="utf-8")
    assert html.count("Stability margins") >= 3  # hinf, dk and the reference K1


# Ball: real parameter blocks (mixed mu), D-K iterations, the nonlinear study's time responses, a reference;
# stage: a two-degree-of-freedom loop-shaping design on the 6-input, 5-output plant (no mu), discretized.
REPORTS = {
    "ball_small": ({"mu bounds of dk", "mu per iteration of dk", "controller Bode plot of dk",
                    "time responses of dk (nominal)", "time responses of dk (nonlinear_X4.0mm)", "mu bounds of K_hat",
                    "controller Bode plot of K_hat", "loop functions"}, ("D-K iterations", "Stability margins")),
    "stage_small": ({"controller Bode plot of tdf_eq25", "time responses of tdf_eq25 (nominal)", "loop functions"},
                    ("Stability margins",)),
}


@pytest.mark.parametrize("name", [pytest.param("ball_small", marks=pytest.mark.slow), "stage_small"])
def test_ball_and_stage_reports_render_in_chromium(name, tmp_path):
    if _chromium() is None:
        pytest.skip("no Chromium on this machine (Debian package 'chromium'; the Makefile installs it for CI)")
    out = run_design_file(ROOT / "tests" / "data" / f"{name}.yaml", tmp_path / "out")
    html, n_images, n_broken = _render(out.report_path, tmp_path)
    assert n_broken == 0 and n_images == len(re.findall(r"<img ", html))
    expected, headings = REPORTS[name]
    alts = set(re.findall(r'<img [^>]*alt="([^"]+)"', html))
    assert expected <= alts, expected - alts
    for heading in headings:
        assert heading in html
    if name == "stage_small":
        # the 2-DOF design's loop functions are computed (its y columns, negated, close the loop)
        assert "loop functions not computed" not in html
