"""Reports on a sweep: tidy tables (`load_sweep`, the notebook API), the paper's figures, a Markdown summary."""

from retarget_lab.reports.tables import SweepTables, load_sweep

__all__ = ["SweepTables", "load_sweep"]
