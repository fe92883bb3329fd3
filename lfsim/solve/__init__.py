"""Reconstructions of a :class:`~lfsim.io.Capture`: patchwise sparse coding over light field
atoms (:func:`reconstruct`) and the linear MMSE (ridge) reconstructor (:mod:`~lfsim.solve.lmmse`)."""

from .baselines import hold_view_mean, no_angle, view_mean
from .lmmse import lmmse_reconstruct, ridge_reconstruct_lightfield
from .reconstruct import reconstruct

__all__ = ["reconstruct", "ridge_reconstruct_lightfield", "lmmse_reconstruct", "no_angle", "view_mean", "hold_view_mean"]
