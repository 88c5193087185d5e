"""selseg: robust selective segmentation (segmentation + per-pixel OoD detection)."""

__version__ = "0.1.0"

from selseg.losses.oodcon import oodcon_loss
from selseg.model.segmenter import build_model

__all__ = ["__version__", "build_model", "oodcon_loss"]
