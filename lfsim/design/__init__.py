"""Design metrics and mask optimisation: tau (mean transmission), mu = ||I - G^T G||_F
(paper Sec. 4.3, 4.6), and codes that minimise mu under 0 <= f <= 1, mean(f) >= tau (Eq. 8).

One job per module: :mod:`.coherence` (mu of a patch matrix or a design), :mod:`.projection`
(the feasible set), :mod:`.codes` (codes -> patch weights), :mod:`.objective` (mean mu and its
gradient), :mod:`.task` (the task-driven objective), :mod:`.optimise` (the search) and
:mod:`.maskfile` (the mask file)."""

from .codes import Block, CodeModel, Shot, aperture_model, dual_layer_model, mask_model
from .coherence import coherence, coherence_dense, design_mu
from .maskfile import load_mask, save_mask
from .objective import CoherenceObjective, Objective, codes_mu, operator_mu
from .optimise import (OptimisationResult, SearchSettings, binarise, optimise_aperture, optimise_codes,
                       optimise_dual_layer, optimise_mask)
from .projection import check_feasible_tau, project_box_mean

__all__ = ["Block", "CodeModel", "Shot", "aperture_model", "dual_layer_model", "mask_model", "coherence",
           "coherence_dense", "design_mu", "load_mask", "save_mask", "CoherenceObjective", "Objective", "codes_mu",
           "operator_mu", "OptimisationResult", "SearchSettings", "binarise", "optimise_aperture", "optimise_codes",
           "optimise_dual_layer", "optimise_mask", "check_feasible_tau", "project_box_mean"]
