"""Reports on a sweep: tidy tables (`load_sweep`), the paper's figures and a Markdown summary.

`load_sweep("multirun/ann_search")` is the notebook API; `retarget-lab-report` (cli.py) writes everything.
"""

from retarget_lab.reports.tables import SweepTables, load_sweep

__all__ = ["SweepTables", "load_sweep"]
