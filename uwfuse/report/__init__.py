"""Run reports: figures (PNG) and one self-contained ``report.html`` from a run folder."""

from uwfuse.report.figures import make_figures
from uwfuse.report.html import write_report
from uwfuse.report.rundir import RunData, load_run

__all__ = ["RunData", "load_run", "make_figures", "write_report"]
