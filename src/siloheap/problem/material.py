"""The material: the constants of the Hadeler–Kuttler model, given as such or from physical ones."""

from dataclasses import dataclass

from .. import schema
from ..errors import CaseError
from . import units

__all__ = ["Material"]


@dataclass(frozen=True)
class Material(schema.Table):
    r"""Constants of the two-layer model

    .. math::

        v_t = \beta \nabla\cdot(v \nabla u) - \gamma(\alpha - |\nabla u|) v + f,
        \qquad u_t = \gamma(\alpha - |\nabla u|) v .

    Parameters
    ----------
    alpha : float
        Critical slope (tangent of the angle of repose), > 0.
    beta : float
        Mobility of the rolling grains, > 0.
    gamma : float
        Collision (exchange) rate between the layers, > 0.
    angle_of_repose : str, optional
        The angle φ with units ("25 deg"), instead of alpha: α = tan φ.
    rolling_length, exchange_rate : str or float, optional
        Together, instead of beta and gamma: the rolling length ℓ (a length) and the
        exchange rate γ (per time), β = ℓ γ.
    bulk_density : str or float, optional
        ρ_b (a mass per volume): turns a source's feed (mass per time) into an
        intensity, and a stored volume into a mass.

    Each may be a quantity with units (docs/units.md); after construction alpha, beta
    and gamma hold the model's constants (in SI for a case in units) and the three
    keys they were computed from are None.

    References
    ----------
    Finzi Vita, MASCOT 2015, §1; docs/method.md §1.
    """

    alpha: float | None = None
    beta: float | None = None
    gamma: float | None = None
    angle_of_repose: str | None = None
    rolling_length: str | float | None = None
    exchange_rate: str | float | None = None
    bulk_density: str | float | None = None

    def __post_init__(self):
        constants = {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma}
        if self.angle_of_repose is not None:
            if self.alpha is not None:
                raise CaseError("material.angle_of_repose", "give alpha or angle_of_repose, not both")
            constants["alpha"] = units.tan_of(self.angle_of_repose, "material.angle_of_repose")
        for given, other in (("rolling_length", "exchange_rate"), ("exchange_rate", "rolling_length")):
            if getattr(self, given) is not None and getattr(self, other) is None:
                raise CaseError(f"material.{given}", f"needs material.{other} (β = ℓ·γ)")
        if self.rolling_length is not None:
            if self.beta is not None or self.gamma is not None:
                raise CaseError("material.rolling_length", "give beta and gamma or rolling_length and exchange_rate, not both")
            ell = units.number(self.rolling_length, "material.rolling_length")
            constants["gamma"] = units.number(self.exchange_rate, "material.exchange_rate")
            constants["beta"] = ell * constants["gamma"]
        for name, value in constants.items():
            value = 1.0 if value is None else value
            object.__setattr__(self, name, units.number(value, f"material.{name}"))
        for name in ("angle_of_repose", "rolling_length", "exchange_rate"):
            object.__setattr__(self, name, None)
        if self.bulk_density is not None:
            object.__setattr__(self, "bulk_density", units.number(self.bulk_density, "material.bulk_density"))
