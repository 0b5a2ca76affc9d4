"""``python -m shadowproof.harness.cli``: the ``shadowproof`` command."""

import sys

from shadowproof.harness.cli.main import main

sys.exit(main())
