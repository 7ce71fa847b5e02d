"""What do learnt options encode: the maze cell or the heading: ``sb3_mo2.experiments.information``, run as a script.

``--help`` and the module's docstring describe it; the flags are the module's ``main``'s.
"""

from __future__ import annotations

from sb3_mo2.experiments.information import main

if __name__ == "__main__":
    main()
