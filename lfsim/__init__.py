"""lfsim: a physically simulated virtual camera testbed for compressive light field photography.

Importing lfsim is cheap: the search for a usable LLVM (>= 17) for drjit happens when
rendering code is first imported (:mod:`lfsim.render.setup`, before drjit is loaded; when none
exists, one warning says so and rendering falls back to Mitsuba's ``scalar_rgb`` variant).
Importing lfsim asks OpenMP threads to sleep, not spin, between parallel regions
(``OMP_WAIT_POLICY=PASSIVE`` unless set): the solvers alternate compiled parallel loops
with multi-threaded BLAS calls, and spinning threads of one steal the cores of the other
(measured: the homotopy LASSO runs 2-3x slower on 2 cores with spinning threads).
"""

from __future__ import annotations

import os as _os

_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

from .errors import LfsimError  # noqa: E402
from .lightfield import LightField, Geometry  # noqa: E402

__all__ = ["LightField", "Geometry", "LfsimError", "__version__"]
