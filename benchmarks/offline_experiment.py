"""The offline Maze2D / AntMaze experiment: ``sb3_mo2.experiments.offline``, run as a script.

    python benchmarks/offline_experiment.py run --config zoo_configs/options_pointmaze_cpu.yml \\
        --name ho2 --method ho2 --alpha 0 --seed 0 --out benchmarks/output/pointmaze_cpu
    python benchmarks/offline_experiment.py summarise --out benchmarks/output/pointmaze_cpu
    python benchmarks/offline_experiment.py select --out OUT --names mo2_a0.2 ho2 ho2-lim_N1 --package DIR

``--help`` and the module's docstring describe the commands.
"""

from __future__ import annotations

import sys

from sb3_mo2.experiments.offline import main

if __name__ == "__main__":
    sys.exit(main())
