"""The desktop viewer: the only package that imports Qt, pyvista and pyvistaqt.

The engine knows nothing of this package; the window listens to the engine's
generator through a worker thread (`worker.py`), which relays it from the engine's
child process (`engine_host.py`).
"""

import os

# pyvistaqt goes through QtPy, which would otherwise pick whichever binding it finds first.
os.environ.setdefault("QT_API", "pyqt5")
