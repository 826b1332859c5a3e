"""The report: pictures of what the synchronisation did (``roadsync report DIR``).

``build_report(out_dir, site_path=None)`` writes ``out_dir/report.html`` and its PNGs in
``out_dir/report/``. matplotlib is imported only when the figures are drawn.
"""

from roadsync.report.build import build_report

__all__ = ["build_report"]
