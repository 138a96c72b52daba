"""The monochrome CMOS sensor: exposure, photon shot noise, read noise, 12-bit quantisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inspection.errors import CameraError

#: below this many expected electrons a pixel's shot noise is drawn from the exact Poisson law;
#: above it the normal approximation N(λ, λ) is used (indistinguishable there, and 10× faster)
POISSON_EXACT_BELOW_E = 30.0


@dataclass(frozen=True)
class SensorModel:
    """A linear 12-bit sensor.

    ``photon_rate_e_per_ms`` is the signal (electrons per ms of exposure) of a pixel that sees a
    white (reflectance 1) surface on the lens axis; ``conversion_e_per_dn`` the electrons per
    digital number at unit gain; ``gain`` a linear analogue gain; ``read_noise_e`` the RMS read
    noise; ``black_level_dn`` the offset added before quantisation.
    """

    full_well_e: float = 10500.0
    photon_rate_e_per_ms: float = 400.0
    conversion_e_per_dn: float = 2.6
    read_noise_e: float = 2.2
    dark_current_e_per_ms: float = 0.005
    black_level_dn: float = 64.0
    bits: int = 12

    def __post_init__(self) -> None:
        for name in ("full_well_e", "photon_rate_e_per_ms", "conversion_e_per_dn"):
            if not getattr(self, name) > 0:
                raise CameraError(f"sensor {name} must be > 0, got {getattr(self, name)}")
        if self.read_noise_e < 0 or self.dark_current_e_per_ms < 0:
            raise CameraError("sensor read_noise_e and dark_current_e_per_ms must be >= 0")
        if not 8 <= self.bits <= 16:
            raise CameraError(f"sensor bits must be 8..16, got {self.bits}")

    @property
    def max_dn(self) -> int:
        """Largest digital number (4095 for 12 bits)."""
        return (1 << self.bits) - 1

    def expose(self, irradiance: np.ndarray, *, exposure_ms: float, gain: float,
               rng: np.random.Generator) -> np.ndarray:
        """Turn relative irradiance (1 = white surface on axis) into a uint16 raw frame.

        Expected electrons ``λ = irradiance · rate · t + dark · t`` (clipped at the full well),
        photon shot noise (Poisson), Gaussian read noise, then ``DN = round(e · gain / k +
        black)`` clipped to the 12-bit range.
        """
        if not exposure_ms > 0:
            raise CameraError(f"exposure_ms must be > 0, got {exposure_ms}")
        if not gain > 0:
            raise CameraError(f"gain must be > 0, got {gain}")
        lam = np.asarray(irradiance, dtype=np.float32) * np.float32(
            self.photon_rate_e_per_ms * exposure_ms)
        lam += np.float32(self.dark_current_e_per_ms * exposure_ms)
        np.clip(lam, 0.0, self.full_well_e, out=lam)
        read_var = np.float32(self.read_noise_e ** 2)
        # shot and read noise are independent Gaussians where λ is large: one draw of
        # N(λ, λ + σ_read²) per pixel; dim pixels get exact Poisson plus the read noise
        electrons = rng.standard_normal(lam.shape, dtype=np.float32)
        electrons *= np.sqrt(lam + read_var)
        electrons += lam
        low = lam < POISSON_EXACT_BELOW_E
        n_low = int(np.count_nonzero(low))
        if n_low:
            electrons[low] = (rng.poisson(lam[low]).astype(np.float32)
                              + rng.standard_normal(n_low, dtype=np.float32)
                              * np.float32(self.read_noise_e))
        np.clip(electrons, 0.0, self.full_well_e, out=electrons)
        dn = electrons * np.float32(gain / self.conversion_e_per_dn) + np.float32(
            self.black_level_dn)
        np.rint(dn, out=dn)
        np.clip(dn, 0, self.max_dn, out=dn)
        return dn.astype(np.uint16)
