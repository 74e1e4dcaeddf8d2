"""Command line: ``maglev design | analyze | report``.

Thin on purpose: parse arguments, call the library, print, map errors to exit
codes (0 success, 3 a requirement not met, 1 numerical failure, 2 bad spec or
arguments; the worst of a batch). Tracebacks only with ``--debug``.
"""

from __future__ import annotations

import sys
import traceback
from pathlib import Path
from typing import Callable, Optional

import typer

from maglev_cli.errors import MaglevError, SpecError
from maglev_cli.spec.keys import quick_check_file  # no pydantic: a misspelt key is refused in ~0.2 s

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Robust-controller design pipeline for magnetic suspension systems.",
    context_settings={"help_option_names": ["-h", "--help"]},
    rich_markup_mode=None,  # plain click help: flags show as flags (rich help printed "<bool>" beside them)
)

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        from maglev_cli import __version__

        typer.echo(f"maglev {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors.", metavar=""),
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", metavar="",
                                 callback=_version, is_eager=True),
) -> None:
    _state["debug"] = debug


_terminal: dict = {}


def _progress(line: str) -> None:
    """Progress lines: colour and live stage timers on a terminal, plain lines when piped."""
    channel = _terminal.get("channel")
    if channel is None or channel.stream is not sys.stdout:  # a new stdout (tests' runners): a new channel
        from maglev_cli.progress import TerminalProgress

        _terminal["channel"] = TerminalProgress(sys.stdout)
    _terminal["channel"](line)


def _end_progress() -> None:
    """Stop the live rows before tables are printed."""
    channel = _terminal.get("channel")
    if channel is not None:
        channel.close()


def _guard(fn: Callable[[], None]) -> None:
    """Run ``fn`` and turn maglev errors into one message and an exit code."""
    try:
        try:
            fn()
        finally:
            _end_progress()
    except SpecError as exc:
        if _state["debug"]:
            traceback.print_exc()
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2)
    except MaglevError as exc:
        if _state["debug"]:
            traceback.print_exc()
        typer.echo(f"error ({type(exc).__name__}): {exc}", err=True)
        raise typer.Exit(1)
    except KeyboardInterrupt:
        typer.echo("interrupted; the output folder holds the previous result (or this run's, if it had "
                   "finished writing)", err=True)
        raise typer.Exit(130)
    except (OSError, MemoryError, RecursionError, ArithmeticError, ValueError, RuntimeError, TypeError,
            KeyError, IndexError, AttributeError) as exc:  # a library error escaping: no traceback (issue 11)
        if _state["debug"]:
            traceback.print_exc()
        text = " ".join(str(exc).split())[:500]
        typer.echo(f"error ({type(exc).__module__}.{type(exc).__name__}): {text} (rerun with --debug for the "
                   "traceback)", err=True)
        raise typer.Exit(1)


def _table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """Plain-text table with right-aligned columns."""
    cells = [[h for _, h in columns]] + [[_fmt(r.get(k)) for k, _ in columns] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(v) -> str:
    """Cell text: 4 significant digits, '-' for missing, yes/NO for flags."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


SUMMARY_COLUMNS = [
    ("name", "design"),
    ("method", "method"),
    ("gamma", "gamma"),
    ("mu_peak", "mu peak"),
    ("mu_lower_peak", "mu lower"),
    ("gap_pct", "gap %"),
    ("mu_peak_omega", "at rad/s"),
    ("stable", "stable"),
    ("rs_peak", "RS mu"),
    ("complex_peak", "complex mu"),
    ("np_peak", "NP"),
    ("orders", "orders f/r/d"),
    ("time_s", "time s"),
    ("verdict", "requirements"),
]


SIMULATION_COLUMNS = [
    ("design", "design"),
    ("case", "simulation"),
    ("stable", "stable"),
    ("overshoot_pct", "overshoot %"),
    ("peak", "peak"),
    ("rise_ms", "rise ms"),
    ("settling_ms", "settling ms"),
]

SWEEP_COLUMNS = [("run", "run"), ("changed", "changed"), ("gamma", "gamma"), ("overshoot_pct", "overshoot %"),
                 ("rise_ms", "rise ms"), ("settling_ms", "settling ms"), ("status", "status")]

EFFECT_COLUMNS = [("parameter", "parameter"), ("values", "range"), ("overshoot_effect", "overshoot"),
                  ("rise_time_effect", "rise time"), ("settling_time_effect", "settling time")]


@app.command()
def design(
    specs: list[Path] = typer.Argument(..., help="One or more spec files (YAML)."),
    out: Path = typer.Option(Path("results"), "--out", help="Output folder; writes OUT/<name>/<name>.h5 and report.html."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Specs run in parallel on N local processes (1: one after another)."),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="Dask scheduler tcp://HOST:PORT for the runs (default: $MAGLEV_SCHEDULER)."),
    summary: Optional[Path] = typer.Option(None, "--summary", help="Write a JSON summary of the batch (docs/ci.md)."),
    junit: Optional[Path] = typer.Option(None, "--junit", help="Write a JUnit XML file: one test case per requirement."),
    only: list[str] = typer.Option([], "--only", help="Run only this design (repeatable)."),
    skip: list[str] = typer.Option([], "--skip", help="Leave this design out (repeatable)."),
    quiet_: bool = typer.Option(False, "--quiet", "-q", help="No progress or tables: one verdict line per spec."),
) -> None:
    """Run the whole pipeline on each SPEC and write its HDF5 file and HTML report.

    Exit code: 0 every requirement met, 3 a run finished with a requirement not met,
    1 a numerical failure, 2 a bad spec or bad arguments; the worst of a batch.
    """
    bad = []
    for s in specs:  # refuse bad specs before importing the numerical stack (under 1 s)
        try:
            quick_check_file(s)  # unknown keys, before pydantic is imported (under 0.5 s)
            from maglev_cli.spec.load import load_spec

            load_spec(s)
        except SpecError as exc:
            bad.append(f"error: {exc}" if len(specs) == 1 else f"error: {s}: {exc}")
    if len(bad) == len(specs) and summary is None and junit is None:
        for line in bad:
            typer.echo(line, err=True)
        raise typer.Exit(2)
    from maglev_cli.pipeline.batch import run_batch
    from maglev_cli.pipeline.batch_report import write_junit, write_summary

    progress = (lambda _line: None) if quiet_ else _progress

    def show(record) -> None:
        label = record.name or str(record.path)
        if record.skipped:
            typer.echo(f"{label}: skipped (every design left out by --only/--skip)")
            return
        if record.run is None or record.error:
            typer.echo(f"error: {record.path}: {record.error}", err=True)
        if record.run is None:
            return
        if quiet_:
            from maglev_cli.pipeline.summary import verdict_lines

            typer.echo(f"{label}: " + "; ".join(verdict_lines(record.run)))
            return
        _print_run(record)

    exit_code = []

    def run() -> None:
        batch = run_batch([str(s) for s in specs], out, jobs=jobs, scheduler=scheduler, only=only, skip=skip,
                          progress=progress, on_record=show)
        if summary is not None:
            typer.echo(f"wrote {write_summary(batch, summary)}")
        if junit is not None:
            typer.echo(f"wrote {write_junit(batch, junit)}")
        if len(specs) > 1:
            bad = [f"{r.name or r.path} ({r.status})" for r in batch.records if r.exit_code]
            typer.echo(f"\n{len(batch.records) - len(bad)} of {len(batch.records)} specs succeeded"
                       + (f"; not passed: {', '.join(bad)}" if bad else "") + f" ({batch.wall_time_s:.1f} s)")
        exit_code.append(batch.exit_code)

    _guard(run)  # typer.Exit is raised outside the guard (the guard maps library errors to exit 1)
    if exit_code and exit_code[0]:
        raise typer.Exit(exit_code[0])


def _print_run(record) -> None:
    """The summary tables of one finished spec, its verdict lines and the files written."""
    from maglev_cli.pipeline.summary import (run_summary_rows, simulation_rows, sweep_rows, verdict_lines,
                                             worst_case_lines)

    _end_progress()

    run = record.run
    typer.echo("")
    typer.echo(_table(run_summary_rows(run), SUMMARY_COLUMNS))
    sims = simulation_rows(run)
    if sims:
        typer.echo("")
        typer.echo(_table(sims, SIMULATION_COLUMNS))
    for sw in run.sweeps:
        typer.echo("")
        typer.echo(f"sweep {sw.name} ({len(sw.rows)} runs of {sw.design}, {sw.wall_time_s:.1f} s on {sw.workers} workers):")
        typer.echo(_table(sweep_rows(sw), SWEEP_COLUMNS))
        if sw.effects:
            typer.echo("")
            typer.echo(_table(list(sw.effects), EFFECT_COLUMNS))
    typer.echo("")
    for line in verdict_lines(run):
        typer.echo(f"requirements {line}")
    for line in worst_case_lines(run):
        typer.echo(f"worst case {line}")
    if record.output is not None:
        typer.echo(f"wrote {record.output.h5_path}")
        typer.echo(f"wrote {record.output.report_path}")
        typer.echo(f"total wall time {record.output.wall_time_s:.2f} s")


@app.command()
def analyze(
    source: Path = typer.Argument(..., help="A spec (YAML) or a result file (.h5)."),
    controller: Optional[str] = typer.Option(
        None, "--controller", help="Analyse only this controller (a reference name, or <design>/<level> in a result)."
    ),
    out: Path = typer.Option(Path("results"), "--out", help="For a spec: output folder of <name>/<name>-analysis.h5."),
) -> None:
    """Mu analysis of the controllers of a spec (references) or of a stored result."""

    def run() -> None:
        from maglev_cli.pipeline.analyze import analyze_source

        rows, stored = analyze_source(source, controller, _progress, out)
        typer.echo("")
        typer.echo(_table(rows, SUMMARY_COLUMNS[:1] + SUMMARY_COLUMNS[3:11]))
        if stored:
            typer.echo(f"stored verification groups in {stored}")

    _guard(run)


@app.command("mu")
def mu_matrix(
    spec: Optional[Path] = typer.Argument(None, help="A mu spec (YAML: matrix, blocks); or use --matrix/--blocks."),
    matrix: Optional[Path] = typer.Option(None, "--matrix", help="Matrix file: .csv, .txt (entries like 1+2j) or .npy."),
    blocks: Optional[str] = typer.Option(
        None, "--blocks", help="Blocks of Delta in the order of M's rows: rN real scalar (N repeats), cN complex "
                               "scalar, fRxC full block (R x C of Delta), e.g. 'r1,r1,c1,f2x2'."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the result as JSON to this file."),
) -> None:
    """Bounds on mu of a constant matrix: upper and lower bound, gap, scalings and the destabilizing Delta."""

    def run() -> None:
        import json

        from maglev_cli.pipeline.tools import format_mu, mu_command

        r = mu_command(spec, matrix, blocks)
        for line in format_mu(r):
            typer.echo(line)
        if json_out is not None:
            json_out.write_text(json.dumps(r.to_json(), indent=1) + "\n", encoding="utf-8")
            typer.echo(f"wrote {json_out}")

    _guard(run)


@app.command("reduce")
def reduce_cmd(
    source: Path = typer.Argument(..., help="A system spec (YAML: ss/tf/zpk...) or a design spec with references."),
    order: Optional[int] = typer.Option(None, "--order", help="Target order (none: print the Hankel singular values)."),
    method: Optional[str] = typer.Option(None, "--method", help="balanced (truncation), residualize or hankel."),
    reference: Optional[str] = typer.Option(None, "--reference", help="The reference controller of a design spec."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the reduced system as a spec (ss form) here."),
) -> None:
    """Hankel singular values and reduction of a given system or reference controller."""

    def run() -> None:
        from maglev_cli.pipeline.tools import format_reduce, reduce_command, reduced_yaml

        r = reduce_command(source, order, method, reference, _progress)
        _end_progress()
        for line in format_reduce(r):
            typer.echo(line)
        if out is not None:
            out.write_text(reduced_yaml(r), encoding="utf-8")
            typer.echo(f"wrote {out}")

    _guard(run)


@app.command()
def report(result: Path = typer.Argument(..., help="Result file (.h5) written by 'maglev design'.")) -> None:
    """Rebuild the HTML report from the result file alone."""

    def run() -> None:
        from maglev_cli.artifacts.read import check_result_file
        from maglev_cli.pipeline.report import write_report as build_report

        check_result_file(result)
        path = build_report(result, result.parent / "report.html")
        typer.echo(f"wrote {path}")

    _guard(run)


@app.command()
def export(
    result: Path = typer.Argument(..., help="Result file (.h5) written by 'maglev design'."),
    design: Optional[str] = typer.Option(None, "--design", help="The design (needed when several have the level)."),
    level: str = typer.Option("discrete", "--level", help="discrete, reduced or full (C needs discrete)."),
    fmt: str = typer.Option(..., "--format", help="c (C99 header, source and harness), mat (MATLAB v5) or json."),
    precision: Optional[str] = typer.Option(
        None, "--precision", help="float32 (C default), float64, or Q-format fixed point fixed16 / fixed32 (C)."
    ),
    realization: Optional[str] = typer.Option(
        None, "--realization", help="dense, modal or sos (SISO); C default: the cheapest that passes the check."
    ),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default: export/ beside the result)."),
) -> None:
    """Export a stored controller: C code after a word-length check, or MAT / JSON files."""

    def run() -> None:
        from maglev_cli.pipeline.export import export_result

        done = export_result(result, design, level, fmt, precision, realization, out, _progress)
        for path in done.files:
            typer.echo(f"wrote {path}")

    _guard(run)


def main() -> None:  # pragma: no cover - console entry for python -m
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
