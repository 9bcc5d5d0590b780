"""gem_viewer: exact 3D shape correspondence with 2D-GEM (engine, CLI, desktop viewer)."""

__version__ = "0.1.0"
