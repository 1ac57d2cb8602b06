"""The ``snpd`` command: :mod:`snpd.cli.main` builds the parser, one module per subcommand."""

from snpd.cli.main import main

__all__ = ["main"]
