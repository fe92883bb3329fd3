"""Every figure lfsim draws: generic plots (:mod:`~lfsim.viz.plots`), atom mosaics
(:mod:`~lfsim.viz.atoms`), the 3D set-up view (:mod:`~lfsim.viz.setup`, pyvista) and the
demo figure (:mod:`~lfsim.viz.demo`).  matplotlib and pyvista load on first use."""

from .plots import (atom_panels, epis, histograms, image_panels, line_plot, pareto_front, pareto_plot, to_display,
                    view_grid, white_level)

__all__ = ["atom_panels", "epis", "histograms", "image_panels", "line_plot", "pareto_front", "pareto_plot",
           "to_display", "view_grid", "white_level"]
