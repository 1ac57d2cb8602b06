"""``python -m snpd.cli``: the ``snpd`` command."""

import sys

from snpd.cli.main import main

sys.exit(main())
