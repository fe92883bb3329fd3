"""Linear forward models of coded light field cameras (see :mod:`lfsim.optics.designs`)."""

from .base import LinearOperator, Stacked, dottest
from .pixelwise import PixelwiseOperator, stack_shots
from .designs import (CATALOGUE, DESCRIPTIONS, CameraDesign, CodedAperture, CodedLenslet, DualLayer,
                      Lenslet, MaskAtOffset, design_from_dict, design_names, get_design)
from . import patterns

__all__ = ["LinearOperator", "Stacked", "dottest", "PixelwiseOperator", "stack_shots", "CATALOGUE", "DESCRIPTIONS",
           "CameraDesign", "CodedAperture", "CodedLenslet", "DualLayer", "Lenslet", "MaskAtOffset",
           "design_from_dict", "design_names", "get_design", "patterns"]
