"""Fluid properties: density ρ_f and dynamic viscosity μ of a Newtonian fluid.

Presets at 20 °C and one standard atmosphere (101.325 kPa):

* :data:`AIR` — dry air.  Density from the ideal-gas law ρ = p / (R T) with the
  specific gas constant of dry air R = R_u / M = 8.314462618 / 0.0289647
  = 287.05 J/(kg K) (M from the U.S. Standard Atmosphere 1976), giving 1.204 kg/m³.
  Viscosity from Sutherland's law μ = β T^{3/2} / (T + S) with β = 1.458e-6
  kg/(m s K^{1/2}) and S = 110.4 K (U.S. Standard Atmosphere 1976, eq. 51), giving
  1.813e-5 Pa s.
* :data:`WATER` — pure liquid water.  ρ = 998.21 kg/m³ (IAPWS-95, W. Wagner and
  A. Pruß, J. Phys. Chem. Ref. Data 31, 387, 2002) and μ = 1.0016e-3 Pa s (IAPWS 2008
  viscosity formulation, M. L. Huber et al., J. Phys. Chem. Ref. Data 38, 101, 2009).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Fluid", "AIR", "WATER", "air_at", "STANDARD_PRESSURE"]

#: one standard atmosphere [Pa]
STANDARD_PRESSURE = 101325.0
_UNIVERSAL_GAS_CONSTANT = 8.314462618      # J/(mol K), CODATA 2018 (exact)
_MOLAR_MASS_DRY_AIR = 0.0289647            # kg/mol, U.S. Standard Atmosphere 1976
_SUTHERLAND_BETA = 1.458e-6                # kg/(m s K^1/2)  (U.S. Standard Atmosphere 1976)
_SUTHERLAND_S = 110.4                      # K


def _positive_finite(x) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)
            and math.isfinite(x) and x > 0)


@dataclass(frozen=True)
class Fluid:
    """A Newtonian fluid.

    density ρ_f [kg/m³], dynamic viscosity μ [Pa s]; ``name`` is for messages and
    output only.
    """

    density: float
    viscosity: float
    name: str = "fluid"

    def __post_init__(self):
        for field_name, unit in (("density", "kg/m^3"), ("viscosity", "Pa s")):
            value = getattr(self, field_name)
            if not _positive_finite(value):
                raise ValueError(f"fluid {self.name!r}: {field_name} = {value!r} is invalid; "
                                 f"allowed: a finite number > 0 ({unit})")


def air_at(temperature: float = 293.15, pressure: float = STANDARD_PRESSURE) -> Fluid:
    """Dry air at ``temperature`` [K] and ``pressure`` [Pa]: ideal gas + Sutherland's law.

    Sutherland's law is meant for the lower atmosphere (about 180–330 K); it is not
    for high temperatures or pressures far from atmospheric.
    """
    if not (_positive_finite(temperature)):
        raise ValueError(f"air: temperature = {temperature!r} is invalid; allowed: a finite number > 0 (K)")
    if not (_positive_finite(pressure)):
        raise ValueError(f"air: pressure = {pressure!r} is invalid; allowed: a finite number > 0 (Pa)")
    gas_constant = _UNIVERSAL_GAS_CONSTANT / _MOLAR_MASS_DRY_AIR
    density = pressure / (gas_constant * temperature)
    viscosity = _SUTHERLAND_BETA * temperature**1.5 / (temperature + _SUTHERLAND_S)
    return Fluid(density=density, viscosity=viscosity, name="air")


#: dry air at 20 °C, 101.325 kPa: ρ_f = 1.204 kg/m³, μ = 1.813e-5 Pa s (1.8134e-5)
AIR = air_at(293.15)
#: water at 20 °C, 101.325 kPa: ρ_f = 998.21 kg/m³, μ = 1.0016e-3 Pa s
WATER = Fluid(density=998.21, viscosity=1.0016e-3, name="water")
