"""``python -m sb3_mo2.cli``: the ``sb3-mo2`` command."""

import sys

from sb3_mo2.cli.dispatch import main

sys.exit(main())
