"""What the sensor adds after the optics: exposure, Poisson-Gaussian noise, saturation,
quantisation.  Kept apart from the (linear, adjoint-tested) optics.

Two views of one sensor physics:

* :class:`SensorModel` - the normalised sensor of simulated captures: exposure, shot noise
  (``photons`` at full well), read noise, ADC bits and clipping in units of the white level,
  returned in radiance units so that ``images ~ Phi l``;
* :class:`RawSensor` - the raw-DN sensor of a prototype (:mod:`lfsim.rig`): black level,
  fixed per-pixel dark offsets, shot noise (``full_well`` electrons), read noise in DN, an
  ``bits``-bit ADC and the file encoding (linear DN, or a developed gamma / sRGB curve).

The raw sensor's file side lives in one place, :class:`FileCoding`, in both directions: DN to
file codes (``encode``, what a camera writes) and back (``decode``), saturation, and the
normalised signal of a dark-subtracted frame (``signal``) -- the forward model the simulated rig
records with and the inverse a rig folder's frames are read with (tested as a round trip).

Units: the optics produces an image in radiance units.  ``exposure`` maps it to the
normalised sensor signal (1 = full well / white level).  Noise and clipping act there; the
result is mapped back to radiance units so ``images ~ Phi l`` holds for reconstruction.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .colour import ENCODINGS, decode_curve, encode_curve
from .errors import LfsimError, check_array


#: the largest read noise a sensor model takes, in units of its white level
MAX_READ_NOISE = 1e3
#: the exposure range the arithmetic carries (radiance x exposure, then / exposure, in float32)
MIN_EXPOSURE, MAX_EXPOSURE = 1e-12, 1e6


#: above this mean count the Poisson draw is its normal limit (relative error of the variance
#: below 1e-7; numpy's Poisson sampler refuses means beyond about 9e18)
POISSON_NORMAL = 1e7


def shot_noise(rng: np.random.Generator, mean: np.ndarray) -> np.ndarray:
    """Photon counts of the given means: Poisson, and its normal limit (mean + sqrt(mean) N(0, 1),
    never negative) where the mean is above :data:`POISSON_NORMAL`."""
    mean = np.asarray(mean, np.float64)
    big = mean > POISSON_NORMAL
    if not big.any():
        return rng.poisson(mean).astype(np.float64)
    out = np.empty_like(mean)
    out[~big] = rng.poisson(mean[~big])
    m = mean[big]
    out[big] = np.maximum(m + np.sqrt(m) * rng.standard_normal(m.shape), 0.0)
    return out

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
        for name in ("exposure", "photons", "read_noise", "bits"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))):
                raise LfsimError(f"sensor: {name} must be a number, got {v!r}")
        if not isinstance(self.saturate, (bool, np.bool_)):
            raise LfsimError(f"sensor: saturate must be true or false, got {self.saturate!r}")
        if not (np.isfinite(self.exposure) and MIN_EXPOSURE <= self.exposure <= MAX_EXPOSURE):
            raise LfsimError(f"sensor: exposure must lie in [{MIN_EXPOSURE:g}, {MAX_EXPOSURE:g}], got {self.exposure:g} "
                             f"(beyond it the images underflow to zero or overflow)")
        if self.photons is not None and not (np.isfinite(self.photons) and 1 <= self.photons <= 1e15):
            raise LfsimError(f"sensor: photons must lie in [1, 1e15] (photo-electrons at full well; fewer than one "
                             f"records no signal), got {self.photons}")
        if not (np.isfinite(self.read_noise) and 0 <= self.read_noise <= MAX_READ_NOISE):
            raise LfsimError(f"sensor: read noise must lie in [0, {MAX_READ_NOISE:g}] (units of the white level), "
                             f"got {self.read_noise}")
        if self.bits is not None and not (int(self.bits) == self.bits and 1 <= self.bits <= 32):
            raise LfsimError(f"sensor: bits must be an integer in 1..32, got {self.bits}")

    @property
    def ideal(self) -> bool:
        return self.photons is None and self.read_noise == 0 and self.bits is None and not self.saturate

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy, clipped, quantised version of ``image`` (any shape), in radiance units
        (:meth:`record` without its clipping counts)."""
        return self.record(image, rng)[0]

    def record(self, image: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """What the sensor records of ``image`` (any shape): the noisy, clipped, quantised image in
        radiance units, and the shares of its pixels the sensor clipped, counted on the noisy
        signal (noise takes pixels of a scene below the white level over it, and dark ones below
        0): ``saturated_fraction`` at or above the white level (clipped there unless
        ``saturate`` is off and there are no ``bits``; with ``bits``, every pixel read at the top
        code, which is full scale as read), ``clipped_black_fraction`` below 0
        (clipped to 0 by ``saturate`` or the ADC).

        A sensor that would record no signal is refused (:meth:`check_signal`), rather than
        producing a capture of zeros or of noise alone."""
        x = check_array(image, "sensor input", nonneg=True)
        clean = x.astype(np.float64) * self.exposure
        self.check_signal(clean)
        s = clean
        if self.photons is not None:
            s = shot_noise(rng, s * self.photons) / self.photons
        if self.read_noise > 0:
            s = s + rng.normal(0.0, self.read_noise, s.shape)
        clipped = {"saturated_fraction": float((s >= 1.0).mean()) if s.size else 0.0,
                   "clipped_black_fraction": float((s < 0.0).mean()) if s.size and (self.saturate or self.bits)
                   else 0.0}
        if self.saturate:
            s = np.clip(s, 0.0, 1.0)
        if self.bits is not None:
            levels = 2 ** int(self.bits) - 1
            s = np.round(np.clip(s, 0.0, 1.0) * levels) / levels
            if s.size:  # a pixel the ADC rounds to its top code reads full scale: saturated, as read
                clipped["saturated_fraction"] = float((s >= 1.0).mean())
        self.check_signal(clean, s)
        return (s / self.exposure).astype(np.float32), clipped

    def check_signal(self, clean: np.ndarray | None, recorded: np.ndarray | None = None, *,
                     white: float | None = None) -> None:
        """The one rule for a sensor that records nothing of its image: ``clean`` is the exposed
        image (units of the white level), ``recorded`` what the sensor made of it.  Refused:

        * a read noise that buries the whole image: its energy ``||clean||`` (every pixel
          together, the most any estimator could use) below one pixel's noise -- no method can
          tell the signal from zero (a dim scene at unit exposure with ``--noise``);
        * a recording that is one value everywhere (every pixel rounded to the same ADC level,
          or clipped at the white level) where the image varied: the bits are too few for the
          signal's range (``--bits 1`` below half a step), or the exposure too high.

        An image that is itself constant (a black or uniform scene) records as such.

        ``clean`` None: a recording read back (a capture folder, a rig's shot), whose exposed image
        is not known; the caller passes it only where that image varied (the optics' weights vary
        over the pixels).  A recording that is one nonzero value everywhere from a sensor that
        clips (``saturate``, ``bits``) is then refused, as it was when recorded.  ``white``, the
        white level in the recording's units where the caller knows them (a capture folder:
        ``1 / exposure``), narrows that to every pixel at the white level (to float32 rounding):
        one value below it may be a measurement, and a recording in other units (raw counts) is
        not judged by it.  From a sensor that does not clip any recording is a measurement."""
        if clean is None:
            rec = np.asarray(recorded)
            if not (rec.size and (self.saturate or self.bits is not None) and float(np.ptp(rec)) == 0
                    and float(rec.flat[0]) > 0):
                return
            value = float(rec.flat[0])
            if white is not None and abs(value - float(white)) > 1e-6 * float(white):
                return
            if self.bits is None or white is not None:
                raise LfsimError(f"sensor: every pixel reads {value:.10g}, where the optics vary: the sensor saturates "
                                 "and every pixel saturated, so the capture would record nothing; capture it again "
                                 "at a lower exposure")
            raise LfsimError(f"sensor: every pixel reads {value:.10g}, where the optics vary: the {self.bits}-bit "
                             "sensor clipped or rounded every pixel to one level, so the capture would record "
                             "nothing; capture it again with more bits or another exposure")
        peak = float(np.max(clean, initial=0.0))
        spread = float(np.ptp(clean)) if clean.size else 0.0
        if recorded is None:
            energy = float(np.sqrt(np.sum(np.square(clean))))
            if self.read_noise > 0 and 0 < energy < self.read_noise:
                raise LfsimError(f"sensor: the read noise ({self.read_noise:g} of the white level) buries the signal: "
                                 f"the exposed image peaks at {peak:.3g} of the white level (exposure "
                                 f"{self.exposure:g}), all its pixels together carry less than one pixel's noise, so "
                                 f"the capture would hold noise alone; raise the exposure or lower the noise")
            return
        if not (spread > 1e-6 * peak and recorded.size and float(np.ptp(recorded)) == 0):
            return
        value = float(recorded.flat[0])
        lo = float(np.min(clean))
        span = f"the exposed image spans [{lo:.3g}, {peak:.3g}] of the white level at exposure {self.exposure:g}"
        if lo >= 1.0:
            raise LfsimError(f"sensor: every pixel saturates ({span}), so the capture would record nothing; lower "
                             f"the exposure")
        if self.bits is not None:
            raise LfsimError(f"sensor: {self.bits}-bit quantisation leaves no signal: every pixel reads {value:g} of "
                             f"the white level ({span}; one ADC step is {1 / (2 ** int(self.bits) - 1):.3g}); give "
                             f"more bits or change the exposure")
        raise LfsimError(f"sensor: every pixel records {value:g} ({span}): the capture would hold no signal")

    def saturated_fraction(self, image: np.ndarray) -> float:
        """The share of a noise-free ``image``'s pixels the exposure takes to the white level;
        what a noisy sensor clipped is :meth:`record`'s to count."""
        return float((np.asarray(image) * self.exposure >= 1.0).mean())

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "SensorModel":
        return cls(**(d or {}))


#: a noiseless sensor that still clips at the white level
IDEAL = SensorModel(saturate=False)


#: the exponent range of a ``gamma`` file encoding (a display-like curve; beyond it the decoded
#: DN underflow or saturate and a recording looks like a wrong pattern or a black flat field)
MIN_GAMMA, MAX_GAMMA = 0.1, 10.0
#: the widest ADC: its white level is 2^bits - 1 DN
MAX_ADC_BITS = 32
MAX_WHITE_LEVEL = 2 ** MAX_ADC_BITS - 1


@dataclass(frozen=True)
class FileCoding:
    """How raw DN are written to image files and read back: the white and black levels (DN), the
    encoding (linear DN, or a developed ``gamma`` / sRGB curve of ``DN / white_level``) and the
    files' bit depth."""

    white_level: float
    black_level: float = 0.0
    encoding: str = "linear"
    gamma: float = 2.2
    file_bits: int = 16

    def __post_init__(self):
        if self.encoding not in ENCODINGS:
            raise LfsimError(f"sensor: unknown encoding {self.encoding!r}; known: {', '.join(ENCODINGS)}")
        if not (np.isfinite(self.white_level) and 0 < self.white_level <= MAX_WHITE_LEVEL):
            raise LfsimError(f"sensor: white level must lie in (0, {MAX_WHITE_LEVEL}] DN (a {MAX_ADC_BITS}-bit ADC at "
                             f"most), got {self.white_level:g}")
        if not (np.isfinite(self.black_level) and 0 <= self.black_level < self.white_level):
            raise LfsimError(f"sensor: black level {self.black_level:g} must lie below the white level "
                             f"{self.white_level:g}")
        g = self.gamma
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(g) and MIN_GAMMA <= g <= MAX_GAMMA):
            raise LfsimError(f"sensor: gamma must lie in [{MIN_GAMMA:g}, {MAX_GAMMA:g}] (the exponent of a display-like "
                             f"encoding), got {g!r}")
        if self.file_bits not in (8, 16):
            raise LfsimError(f"sensor: file_bits must be 8 or 16, got {self.file_bits}")

    @property
    def code_max(self) -> int:
        return 2 ** int(self.file_bits) - 1

    def encode(self, dn: np.ndarray) -> np.ndarray:
        """DN (already clipped to [0, white_level] and rounded) -> file codes (float, integral)."""
        if self.encoding == "linear":
            return np.asarray(dn, np.float64)
        return np.round(encode_curve(np.asarray(dn, np.float64) / self.white_level, self.encoding, self.gamma)
                        * self.code_max)

    def decode(self, codes: np.ndarray) -> np.ndarray:
        """File codes -> DN (the inverse of :meth:`encode`, up to its rounding)."""
        if self.encoding == "linear":
            return codes
        return self.white_level * decode_curve(codes / self.code_max, self.encoding, self.gamma)

    def saturated(self, codes: np.ndarray) -> int:
        """Pixels recorded at the top of the range."""
        if self.encoding == "linear":
            return int((codes >= self.white_level - 0.5).sum())
        return int((codes >= self.code_max).sum())

    def dn(self, signal: np.ndarray, exposure: float = 1.0, gain: float = 1.0) -> np.ndarray:
        """Normalised signal (1 = white at unit exposure and gain) -> DN above nothing: the
        forward map, before dark offsets, noise and clipping."""
        return self.black_level + np.asarray(signal, np.float64) * (
            (self.white_level - self.black_level) * float(exposure) * float(gain))

    def signal(self, dn: np.ndarray, dark, exposure: float = 1.0, gain: float = 1.0) -> np.ndarray:
        """DN of a frame and its dark reference (a frame or the black level) -> normalised
        signal: the inverse of :meth:`dn`."""
        return (dn - dark) / ((self.white_level - self.black_level) * float(exposure) * float(gain))


@dataclass(frozen=True)
class RawSensor:
    """A raw-DN sensor: what a prototype's camera writes to its image files.

    Parameters
    ----------
    bits : int
        ADC bits; the white level is ``2**bits - 1`` DN.
    black_level : float
        DN recorded without light.
    dsnu : float
        Standard deviation of the fixed per-pixel dark offset, DN.
    full_well : float or None
        Photo-electrons at the white level; ``None`` disables shot noise.
    read_noise : float
        Gaussian read noise, DN.
    encoding : {'linear', 'gamma', 'srgb'}
        File encoding; 'linear' stores DN, the others a developed image.
    gamma : float
        Exponent of the 'gamma' encoding.
    file_bits : int
        Bit depth of the image files (8 or 16).
    seed : int
        Seed of the fixed pattern (dark offsets).
    """

    bits: int = 12
    black_level: float = 0.0
    dsnu: float = 0.0
    full_well: float | None = None
    read_noise: float = 0.0
    encoding: str = "linear"
    gamma: float = 2.2
    file_bits: int = 16
    seed: int = 0

    def __post_init__(self):
        for name in ("bits", "file_bits"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise LfsimError(f"sensor: {name} must be a positive integer, got {v}")
        if self.bits > MAX_ADC_BITS:
            raise LfsimError(f"sensor: bits must be at most {MAX_ADC_BITS}, got {self.bits}")
        self.coding   # the file side's own rules (encoding, gamma, file bits): FileCoding's, the one place
        if self.encoding == "linear" and self.bits > self.file_bits:
            raise LfsimError(f"sensor: {self.bits}-bit linear data do not fit {self.file_bits}-bit files")
        for name in ("black_level", "dsnu", "read_noise"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise LfsimError(f"sensor: {name} must be >= 0, got {v}")
        if self.full_well is not None and not (np.isfinite(self.full_well) and 0 < self.full_well <= 1e12):
            raise LfsimError(f"sensor: full_well must lie in (0, 1e12] electrons, got {self.full_well}")
        if self.black_level >= self.white_level / 2:
            raise LfsimError(f"sensor: black level {self.black_level} leaves too little range below {self.white_level}")
        for name in ("dsnu", "read_noise"):  # beyond the whole range a sensor records nothing but noise
            v = getattr(self, name)
            if v > self.white_level:
                raise LfsimError(f"sensor: {name} {v:g} DN exceeds the {self.bits}-bit sensor's whole range "
                                 f"({self.white_level} DN): it would record only noise")

    @property
    def white_level(self) -> int:
        return 2 ** int(self.bits) - 1

    @property
    def code_max(self) -> int:
        return 2 ** int(self.file_bits) - 1

    @property
    def coding(self) -> FileCoding:
        """The files' side of this sensor (what :mod:`lfsim.rig` reads frames back with)."""
        return FileCoding(float(self.white_level), float(self.black_level), self.encoding, float(self.gamma),
                          int(self.file_bits))

    def dark_offsets(self, shape: tuple[int, int], channels: int) -> np.ndarray:
        """The sensor's fixed per-pixel dark offset (DN), from ``seed``."""
        rng = np.random.default_rng([self.seed, 4242])
        return rng.normal(0.0, self.dsnu, tuple(shape) + (channels,)) if self.dsnu > 0 else \
            np.zeros(tuple(shape) + (channels,))

    def record(self, irradiance: np.ndarray, exposure: float, rng: np.random.Generator) -> np.ndarray:
        """Sensor irradiance (H, W, C) -> file codes (uint8 or uint16), noise and all."""
        x = np.clip(np.asarray(irradiance, np.float64), 0, None) * float(exposure)
        if self.full_well is not None:
            x = shot_noise(rng, x * self.full_well) / self.full_well
        fc = self.coding
        dn = fc.dn(x) + self.dark_offsets(x.shape[:2], x.shape[2])
        if self.read_noise > 0:
            dn = dn + rng.normal(0.0, self.read_noise, dn.shape)
        code = fc.encode(np.clip(np.round(dn), 0, fc.white_level))
        return code.astype(np.uint16 if self.file_bits == 16 else np.uint8)

    def dn_variance(self, signal: np.ndarray, dark_frames: int = 0) -> np.ndarray:
        """Variance (DN^2) of one raw value at normalised ``signal`` (shot, read and
        quantisation noise), plus the noise of a dark reference averaged over ``dark_frames``
        frames (0: the exact black level)."""
        rng_dn = self.white_level - self.black_level
        var_dn = self.read_noise ** 2 + 1 / 12
        if self.full_well is not None:
            var_dn = var_dn + np.asarray(signal, np.float64) * rng_dn ** 2 / self.full_well
        if dark_frames:
            var_dn = var_dn + (self.read_noise ** 2 + 1 / 12) / dark_frames
        return var_dn
