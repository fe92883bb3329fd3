"""The study runner (:mod:`~lfsim.study.runner`: a study is a grid of cells, each one function
returning metrics, cached per cell, tabulated with its findings) and the studies' shared data
kit (:mod:`~lfsim.study.kit`: real light fields, rendered training sets, cached dictionaries; :mod:`~lfsim.study.cells`: the camera-design studies' cells)."""

from .runner import (REAL_LIGHTFIELDS, Context, Study, StudyConfig, atomic_json, cache_dir, cell_key, load_studies,
                     main, register, run_study, studies_dir, write_table)

__all__ = ["REAL_LIGHTFIELDS", "Context", "Study", "StudyConfig", "atomic_json", "cache_dir", "cell_key",
           "load_studies", "main", "register", "run_study", "studies_dir", "write_table"]
