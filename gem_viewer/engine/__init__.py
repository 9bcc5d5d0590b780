"""The 2D-GEM engine: numpy/scipy only, no Qt, no VTK."""
