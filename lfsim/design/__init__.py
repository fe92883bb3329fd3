"""Design metrics: tau (mean transmission) and mu = ||I - G^T G||_F (paper Sec. 4.3, 4.6)."""

from .coherence import coherence, coherence_dense, design_mu

__all__ = ["coherence", "coherence_dense", "design_mu"]
