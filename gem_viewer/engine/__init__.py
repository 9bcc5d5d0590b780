"""The 2D-GEM engine: numpy/scipy only, no Qt, no VTK.

Importing it turns numpy's huge-page advice off for the process (`memory.use_small_pages`:
faster on virtual machines; NUMPY_MADVISE_HUGEPAGE=1 keeps it on).
"""

from .memory import use_small_pages

use_small_pages()
