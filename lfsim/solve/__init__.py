"""Reconstructions of a :class:`~lfsim.io.Capture`: patchwise sparse coding over light field
atoms (:func:`reconstruct`) and the linear MMSE (ridge) reconstructor (:mod:`~lfsim.solve.lmmse`)."""

from .reconstruct import reconstruct

__all__ = ["reconstruct"]
