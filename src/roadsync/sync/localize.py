"""Moved to :mod:`roadsync.localize`, the localiser's own package; this name is kept so
that code importing ``roadsync.sync.localize`` goes on working."""

from roadsync.localize import *  # noqa: F403
from roadsync.localize import __all__  # noqa: F401
