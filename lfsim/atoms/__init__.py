"""Light field atoms: patches, coresets, dictionaries (learned and analytic)."""

from .patches import LightFieldPatches, PatchGrid, SensorPatches, merge_mean, merge_median
from .coreset import coreset
from .bases import dct4, haar4, pca_basis
from .dictionary import Dictionary
from .learn import DictionaryLearner, representation_error
from .training import analytic_dictionary, demo_dictionary, learn_dictionary, resolve_dictionary

__all__ = ["LightFieldPatches", "PatchGrid", "SensorPatches", "merge_mean", "merge_median", "coreset", "dct4",
           "haar4", "pca_basis", "Dictionary", "DictionaryLearner", "representation_error", "analytic_dictionary",
           "demo_dictionary", "learn_dictionary", "resolve_dictionary"]
