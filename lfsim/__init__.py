"""lfsim: a physically simulated virtual camera testbed for compressive light field photography.

Importing lfsim is cheap (the public names load on first use): the search for a usable LLVM (>= 17) for drjit happens when
rendering code is first imported (:mod:`lfsim.render.setup`, before drjit is loaded; when none
exists, one warning says so and rendering falls back to Mitsuba's ``scalar_rgb`` variant).
Importing lfsim asks OpenMP threads to sleep, not spin, between parallel regions
(``OMP_WAIT_POLICY=PASSIVE`` unless set): the solvers alternate compiled parallel loops
with multi-threaded BLAS calls, and spinning threads of one steal the cores of the other
(measured: the homotopy LASSO runs 2-3x slower on 2 cores with spinning threads).
"""

from __future__ import annotations

import os as _os

#: environment variables lfsim set itself (the OpenMP check does not ask the runtime about them)
OWN_ENVIRONMENT: dict = {}
if "OMP_WAIT_POLICY" not in _os.environ:
    _os.environ["OMP_WAIT_POLICY"] = OWN_ENVIRONMENT["OMP_WAIT_POLICY"] = "PASSIVE"

__version__ = "0.1.0"

__all__ = ["LightField", "Geometry", "LfsimError", "__version__"]


def __getattr__(name: str):
    """The public names load on first use, so that ``import lfsim`` (and the console command's
    guard, :mod:`lfsim._entry`) costs nothing until numpy is needed."""
    if name == "LfsimError":
        from .errors import LfsimError
        return LfsimError
    if name in ("LightField", "Geometry"):
        from . import lightfield
        return getattr(lightfield, name)
    raise AttributeError(f"module 'lfsim' has no attribute {name!r}")
