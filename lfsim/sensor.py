"""What the sensor adds after the optics: exposure, Poisson-Gaussian noise, saturation,
quantisation.  Kept apart from the (linear, adjoint-tested) optics.

Units: the optics produces an image in radiance units.  ``exposure`` maps it to the
normalised sensor signal (1 = full well / white level).  Noise and clipping act there; the
result is mapped back to radiance units so ``images ~ Phi l`` holds for reconstruction.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import LfsimError, check_array


@dataclass(frozen=True)
class SensorModel:
    """Sensor settings.

    Parameters
    ----------
    exposure : float
        Gain from radiance to normalised signal (1.0 = white level).
    photons : float or None
        Photo-electrons at full well (signal 1.0); ``None`` = no shot noise.
    read_noise : float
        Gaussian read noise, standard deviation in normalised signal units.
    bits : int or None
        ADC bits; ``None`` = no quantisation.
    saturate : bool
        Clip the normalised signal to [0, 1].
    """

    exposure: float = 1.0
    photons: float | None = None
    read_noise: float = 0.0
    bits: int | None = None
    saturate: bool = True

    def __post_init__(self):
        if not (np.isfinite(self.exposure) and self.exposure > 0):
            raise LfsimError(f"sensor: exposure must be > 0, got {self.exposure}")
        if self.photons is not None and not (np.isfinite(self.photons) and self.photons > 0):
            raise LfsimError(f"sensor: photons must be > 0, got {self.photons}")
        if not (np.isfinite(self.read_noise) and self.read_noise >= 0):
            raise LfsimError(f"sensor: read noise must be >= 0, got {self.read_noise}")
        if self.bits is not None and not (int(self.bits) == self.bits and 1 <= self.bits <= 32):
            raise LfsimError(f"sensor: bits must be an integer in 1..32, got {self.bits}")

    @property
    def ideal(self) -> bool:
        return self.photons is None and self.read_noise == 0 and self.bits is None and not self.saturate

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy, clipped, quantised version of ``image`` (any shape), in radiance units."""
        x = check_array(image, "sensor input", nonneg=True)
        s = x.astype(np.float64) * self.exposure
        if self.photons is not None:
            s = rng.poisson(s * self.photons) / self.photons
        if self.read_noise > 0:
            s = s + rng.normal(0.0, self.read_noise, s.shape)
        if self.saturate:
            s = np.clip(s, 0.0, 1.0)
        if self.bits is not None:
            levels = 2 ** int(self.bits) - 1
            s = np.round(np.clip(s, 0.0, 1.0) * levels) / levels
        return (s / self.exposure).astype(np.float32)

    def saturated_fraction(self, image: np.ndarray) -> float:
        return float((np.asarray(image) * self.exposure >= 1.0).mean())

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "SensorModel":
        return cls(**(d or {}))


#: a noiseless sensor that still clips at the white level
IDEAL = SensorModel(saturate=False)
