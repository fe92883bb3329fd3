"""Reconstructions of a :class:`~lfsim.io.Capture`: patchwise sparse coding over light field
atoms (:func:`reconstruct`) and the linear MMSE (ridge) reconstructor (:mod:`~lfsim.solve.lmmse`)."""

from .lmmse import ridge_reconstruct_lightfield
from .reconstruct import reconstruct

__all__ = ["reconstruct", "ridge_reconstruct_lightfield"]
