"""AntMaze options on a GPU: parallel collection, a wall-clock budget: ``sb3_mo2.experiments.gpu_antmaze``, run as a script.

``--help`` and the module's docstring describe it; the flags are the module's ``main``'s.
"""

from __future__ import annotations

from sb3_mo2.experiments.gpu_antmaze import main

if __name__ == "__main__":
    main()
