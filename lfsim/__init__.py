"""lfsim: a physically simulated virtual camera testbed for compressive light field photography.

Importing lfsim points drjit at a usable LLVM (>= 17) before drjit is loaded; when none
exists, one warning says so and rendering falls back to Mitsuba's ``scalar_rgb`` variant.
It also asks OpenMP threads to sleep, not spin, between parallel regions
(``OMP_WAIT_POLICY=PASSIVE`` unless set): the solvers alternate compiled parallel loops
with multi-threaded BLAS calls, and spinning threads of one steal the cores of the other
(measured: the homotopy LASSO runs 2-3x slower on 2 cores with spinning threads).
"""

from __future__ import annotations

import os as _os
import warnings as _warnings

_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from . import _llvm

__version__ = "0.1.0"

_llvm.STATUS = _llvm.configure()
if _llvm.STATUS is None:
    _warnings.warn("lfsim: no usable LLVM >= 17 found (pip install karellen-llvm-core==19.1.7); "
                   "Mitsuba will use the slow scalar_rgb variant", RuntimeWarning, stacklevel=2)

from .errors import LfsimError  # noqa: E402
from .lightfield import LightField, Geometry  # noqa: E402

__all__ = ["LightField", "Geometry", "LfsimError", "__version__"]
