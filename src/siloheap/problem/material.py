"""The material: the three constants of the Hadeler–Kuttler model."""

from dataclasses import dataclass

from .. import schema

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

    References
    ----------
    Finzi Vita, MASCOT 2015, §1; docs/method.md §1.
    """

    alpha: float = 1.0
    beta: float = 1.0
    gamma: float = 1.0

    def __post_init__(self):
        for name in ("alpha", "beta", "gamma"):
            object.__setattr__(self, name, schema.number(getattr(self, name), f"material.{name}"))
