"""Monitoring calibrated cameras: a moved or re-zoomed camera detected from its residuals
against the reference and re-synchronised (``roadsync monitor``).

``window``: growing track files and the sliding window; ``detect``: the sequential test
(CUSUM with a threshold from the stated false-alarm rate); ``resync``: residuals of
matched vehicles and the re-fit; ``command``: the run and its outputs.
"""

from roadsync.monitor.command import MonitorConfig, run_monitor
from roadsync.monitor.detect import cusum_arl0, cusum_threshold

__all__ = ["MonitorConfig", "cusum_arl0", "cusum_threshold", "run_monitor"]
