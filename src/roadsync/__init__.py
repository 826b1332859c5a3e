"""roadsync: every roadside camera of a site in one global (WGS84) frame.

The public API is listed in ``__all__``; everything else is internal.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
