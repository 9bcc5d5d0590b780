"""The 2D-GEM engine: numpy/scipy only, no Qt, no VTK.

Importing it changes no process-wide setting: the programs choose numpy's page size
(`memory.use_small_pages`), `gem_viewer.match` for the length of its run only.
"""
