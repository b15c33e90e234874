"""``python -m pipeline.cli``: the ``crackle`` command."""

import sys

from pipeline.cli import main

sys.exit(main())
