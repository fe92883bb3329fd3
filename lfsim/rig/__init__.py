"""The real-rig adapter: hardware captures behind the same interfaces as simulations.

A :class:`Rig` captures coded images for a design, returns its calibrated operator, and returns
training light fields.  :class:`FolderRig` reads what a prototype recorded (a folder in the
format of :file:`FORMAT.md` / :file:`folder.schema.json`); :class:`SimulatedRig` records the same
kind of folder through a simulated prototype with stated non-idealities
(:class:`Prototype`).  Both produce :class:`~lfsim.io.Capture` objects that nothing downstream
can tell apart.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .calibrate import Calibration
from .compare import compare, solver_reconstructor
from .folder import FolderRig, MemoryRecording, Recording
from .prototype import Prototype
from .simulated import SimulatedRig, bin_lightfield, write_recording


@runtime_checkable
class Rig(Protocol):
    """What every rig offers (a simulated prototype or files recorded by hardware)."""

    def capture(self, design=None, scene=None):
        """A coded :class:`~lfsim.io.Capture` of ``scene`` through ``design`` (or the rig's
        own), carrying the calibrated operator."""

    def calibrated_operator(self, design=None):
        """The measured :class:`~lfsim.optics.PixelwiseOperator` (``period=None``)."""

    def training_lightfields(self) -> list:
        """Training :class:`~lfsim.lightfield.LightField` objects recorded by the rig."""


__all__ = ["Rig", "FolderRig", "SimulatedRig", "Prototype", "Calibration", "Recording", "MemoryRecording",
           "bin_lightfield", "write_recording", "compare", "solver_reconstructor"]
