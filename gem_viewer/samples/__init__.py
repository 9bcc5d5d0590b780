"""The bundled sample pairs, with exact ground truth: the registry the app, `gem-match --demo`
and the fast tests open. Benchmark meshes (TOSCA, SCAPE, TOPKIDS, FAUST) cannot be
redistributed, so the meshes are a creature made by this project (creature.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..engine.parameter_table import DEFAULT_PRESET

# A source checkout keeps them in the top-level assets/ folder, a wheel in gem_viewer/assets.
_CHECKOUT_ASSETS = Path(__file__).resolve().parents[2] / "assets"
ASSETS_DIR = _CHECKOUT_ASSETS if _CHECKOUT_ASSETS.is_dir() else Path(__file__).resolve().parents[1] / "assets"


@dataclass(frozen=True)
class SamplePair:
    """A source and target mesh with their ground truth ("identity" or a map file)."""

    name: str
    source: Path
    target: Path
    ground_truth: str | Path
    preset: str  # a GemParameters preset name


SAMPLE_PAIRS: dict[str, SamplePair] = {
    "creature": SamplePair("creature", ASSETS_DIR / "creature_a.off", ASSETS_DIR / "creature_b.off",
                           "identity", DEFAULT_PRESET),
    "creature-glued": SamplePair("creature-glued", ASSETS_DIR / "creature_glued.off", ASSETS_DIR / "creature_a.off",
                                 ASSETS_DIR / "creature_glued_to_a.txt", "non-isometric"),
}


def sample_pair(name: str = "creature") -> SamplePair:
    """The bundled pair called `name`; KeyError lists the names there are."""
    try:
        return SAMPLE_PAIRS[name]
    except KeyError:
        raise KeyError(f"no sample pair {name!r}; available: {', '.join(SAMPLE_PAIRS)}") from None
