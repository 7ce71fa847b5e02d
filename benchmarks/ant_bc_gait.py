"""The BC compute needed to keep the AntMaze ant walking: ``sb3_mo2.experiments.ant_bc_gait``, run as a script.

``--help`` and the module's docstring describe it; the flags are the module's ``main``'s.
"""

from __future__ import annotations

from sb3_mo2.experiments.ant_bc_gait import main

if __name__ == "__main__":
    main()
