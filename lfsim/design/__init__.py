"""Design metrics and mask optimisation: tau (mean transmission), mu = ||I - G^T G||_F
(paper Sec. 4.3, 4.6), and codes that minimise mu under 0 <= f <= 1, mean(f) >= tau (Eq. 8)."""

from .coherence import coherence, coherence_dense, design_mu
from .optimise import (OptimisationResult, binarise, load_mask, optimise_aperture, optimise_codes,
                       optimise_dual_layer, optimise_mask, project_box_mean)

__all__ = ["coherence", "coherence_dense", "design_mu", "OptimisationResult", "binarise", "load_mask",
           "optimise_aperture", "optimise_codes", "optimise_dual_layer", "optimise_mask", "project_box_mean"]
