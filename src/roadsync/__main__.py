"""``python -m roadsync``: the same as the ``roadsync`` command."""

from roadsync.cli import main

main()
