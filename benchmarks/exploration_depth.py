"""Random-controller exploration depth of option sets: ``sb3_mo2.experiments.exploration``, run as a script.

``--help`` and the module's docstring describe it; the flags are the module's ``main``'s.
"""

from __future__ import annotations

from sb3_mo2.experiments.exploration import main

if __name__ == "__main__":
    main()
