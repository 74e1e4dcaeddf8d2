"""Orchestration only: the stage order of a design, the whole run of a spec, sweeps, analysis, summaries.

- :mod:`~maglev_cli.pipeline.methods`: the registry of design methods and the dispatch;
- :mod:`~maglev_cli.pipeline.stages`: reduction, discretization and simulation stages (typed results);
- :mod:`~maglev_cli.pipeline.design`: one design from synthesis to its studies; a published controller;
- :mod:`~maglev_cli.pipeline.sweep`: parameter studies over a process pool;
- :mod:`~maglev_cli.pipeline.run`: :func:`run_spec` (no I/O) and :func:`run_design_file` (writes the files);
- :mod:`~maglev_cli.pipeline.report`: the report with every study's section;
- :mod:`~maglev_cli.pipeline.analyze`: ``maglev analyze`` on a spec or a result file;
- :mod:`~maglev_cli.pipeline.tools`: ``maglev mu`` (mu of a constant matrix) and ``maglev reduce`` (a given system);
- :mod:`~maglev_cli.pipeline.summary`: rows of the terminal tables;
- :mod:`~maglev_cli.pipeline.export`: ``maglev export`` (realization screen, word-length check, C / MAT / JSON).
"""

from maglev_cli.pipeline.analyze import analyze_source
from maglev_cli.pipeline.design import analyze_reference, grid_settings, run_design
from maglev_cli.pipeline.methods import METHODS, DesignMethod, synthesize
from maglev_cli.pipeline.report import write_report
from maglev_cli.pipeline.run import RunOutput, run_design_file, run_spec
from maglev_cli.pipeline.sweep import run_sweep

__all__ = ["METHODS", "DesignMethod", "RunOutput", "analyze_reference", "analyze_source", "grid_settings",
           "run_design", "run_design_file", "run_spec", "run_sweep", "synthesize", "write_report"]
