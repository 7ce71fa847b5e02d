"""Do ant options keep the ant upright when run alone: ``sb3_mo2.experiments.ant_flips``, run as a script.

``--help`` and the module's docstring describe it; the flags are the module's ``main``'s.
"""

from __future__ import annotations

from sb3_mo2.experiments.ant_flips import main

if __name__ == "__main__":
    main()
