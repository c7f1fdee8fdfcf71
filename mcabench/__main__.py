"""``python -m mcabench``: the same as the ``mcabench`` command."""

import sys

from mcabench.cli import main

sys.exit(main())
