"""The one pair of display/file encoding curves: linear <-> sRGB, linear <-> plain gamma.

Light field values are linear radiance everywhere inside lfsim; these curves exist only at
the edges: PNG import (:mod:`lfsim.io.importers`), textures, figures, and the developed
image files of a (simulated or real) prototype sensor (:mod:`lfsim.sensor`, :mod:`lfsim.rig`).
The arithmetic runs in the dtype given (float32 for images, float64 for sensor codes).
"""

from __future__ import annotations

import numpy as np

from .errors import LfsimError

ENCODINGS = ("linear", "gamma", "srgb")


def _float(x, dtype):
    return np.clip(np.asarray(x, dtype), 0.0, 1.0)


def encode_curve(x: np.ndarray, encoding: str = "srgb", gamma: float = 2.2, dtype=np.float64) -> np.ndarray:
    """Linear [0, 1] -> encoded [0, 1] (the camera's development curve); values are clipped."""
    x = _float(x, dtype)
    if encoding == "linear":
        return x
    if encoding == "gamma":
        return x ** (1.0 / gamma)
    if encoding == "srgb":
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    raise LfsimError(f"unknown encoding {encoding!r}; known: {', '.join(ENCODINGS)}")


def decode_curve(x: np.ndarray, encoding: str = "srgb", gamma: float = 2.2, dtype=np.float64) -> np.ndarray:
    """Encoded [0, 1] -> linear [0, 1] (inverse of :func:`encode_curve`); values are clipped."""
    x = _float(x, dtype)
    if encoding == "linear":
        return x
    if encoding == "gamma":
        return x ** gamma
    if encoding == "srgb":
        return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    raise LfsimError(f"unknown encoding {encoding!r}; known: {', '.join(ENCODINGS)}")


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB-encoded [0, 1] -> linear, float32."""
    return decode_curve(x, "srgb", dtype=np.float32).astype(np.float32, copy=False)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear -> sRGB-encoded [0, 1] (clipped), float32."""
    return encode_curve(x, "srgb", dtype=np.float32).astype(np.float32, copy=False)
