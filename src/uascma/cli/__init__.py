"""The ``uascma`` command line: one module per command group, the parser in :mod:`.app`.

Importing this package (and building the parser) imports no numerical library: each command
imports what it needs when it runs, so ``uascma --help`` starts fast.
"""

from uascma.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
