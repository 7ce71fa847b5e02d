"""The online transfer experiment (paper Figure 4): ``sb3_mo2.experiments.transfer``, run as a script.

The same commands as ``sb3-mo2 transfer run|flat|routes|summarise|plot``; ``--help`` and the module's docstring
describe them. Runs record this script's command line in their ``summary.json``.
"""

from __future__ import annotations

import sys

from sb3_mo2.experiments.transfer.cli import main

if __name__ == "__main__":
    sys.exit(main(prog=("python", "benchmarks/transfer_experiment.py")))
