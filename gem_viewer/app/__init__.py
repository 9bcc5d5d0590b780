"""The desktop viewer: the only package that imports Qt, pyvista and pyvistaqt.

The engine knows nothing of this package, and this package does not import the CLI.
Without Qt: `session.py` holds what is shown (pair, maps, measures, picked vertex, job
state), `display.py` what each display draws, `script.py` the scripted mode. With Qt:
`window.py` lays out the window and wires it to the session, `files.py` its dialogs and
files, `views.py` and `plots.py` the 3D views and the curves. The window listens to the
engine's generator through a worker thread (`worker.py`), which relays it from the
engine's child process (`engine_host.py`).
"""

import os

# pyvistaqt goes through QtPy, which would otherwise pick whichever binding it finds first.
os.environ.setdefault("QT_API", "pyqt5")
