"""`python -m gem_viewer` opens the desktop app (as `gem-viewer` does)."""

import sys

from .app.main import main

if __name__ == "__main__":  # the engine's spawned process imports this module too
    sys.exit(main())
