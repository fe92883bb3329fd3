"""Linear forward models of coded light field cameras (see :mod:`lfsim.optics.designs`)."""

from .base import LinearOperator, Stacked, dottest
from .pixelwise import PixelwiseOperator
from .designs import (CATALOGUE, DESCRIPTIONS, CameraDesign, CodedAperture, CodedLenslet, DualLayer,
                      Lenslet, MaskAtOffset, design_from_dict, design_names, get_design)
from . import patterns

__all__ = ["LinearOperator", "Stacked", "dottest", "PixelwiseOperator", "CATALOGUE", "DESCRIPTIONS",
           "CameraDesign", "CodedAperture", "CodedLenslet", "DualLayer", "Lenslet", "MaskAtOffset",
           "design_from_dict", "design_names", "get_design", "patterns"]
