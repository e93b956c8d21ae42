"""Materials and cross-sections: small frozen dataclasses validated on construction."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import InputError


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return value


@dataclass(frozen=True)
class Material:
    """Linear elastic isotropic material.

    Parameters
    ----------
    E : float
        Young's modulus [Pa], > 0.
    rho : float
        Density [kg/m^3], > 0.
    nu : float
        Poisson's ratio, in (-1, 0.5). Default 0.3 (the seed does not state one).
    """

    E: float
    rho: float
    nu: float = 0.3

    def __post_init__(self) -> None:
        _positive("material.E (Young's modulus)", self.E)
        _positive("material.rho (density)", self.rho)
        if not (-1.0 < float(self.nu) < 0.5):
            raise InputError(f"material.nu (Poisson's ratio) must lie in (-1, 0.5), got {self.nu!r}")

    @property
    def G(self) -> float:
        """Shear modulus ``E / (2 (1 + nu))``."""
        return self.E / (2.0 * (1.0 + self.nu))
