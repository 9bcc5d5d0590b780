"""The desktop viewer: the only package that imports Qt, pyvista and pyvistaqt.

The engine knows nothing of this package, and this package does not import the CLI.
Without Qt: `session.py` holds what is shown (pair, maps, measures, picked vertex, job
state), `controller.py` does what the viewer does (the jobs, the stage clock, the measures to
ask for), `display.py` what each display draws, `script.py` the scripted mode. With Qt:
`window.py` builds the widgets and draws the session, `files.py` its dialogs and files,
`views.py` and `plots.py` the 3D views and the curves; `worker.py` gives the controller its
threads, which relay the engine's generator from the engine's child process (`engine_host.py`).
No two modules import each other in a circle (pyproject's import contracts).
"""

import os

# pyvistaqt goes through QtPy, which would otherwise pick whichever binding it finds first.
os.environ.setdefault("QT_API", "pyqt5")
