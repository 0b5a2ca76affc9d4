"""``python -m shadowproof.harness.cli``: the ``shadowproof`` command."""

import sys

from shadowproof.harness.cli import main

sys.exit(main())
