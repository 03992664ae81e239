"""Entry point for ``python -m lfdpipe``."""

from lfdpipe.cli import main

main()
