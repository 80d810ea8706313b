"""Admittance laws: a hand wrench in the base frame becomes a commanded TCP twist.

Every law maps ``wrench_base = [Fx, Fy, Fz, Tx, Ty, Tz]`` (N, N·m, base frame) to
``twist_base = [vx, vy, vz, wx, wy, wz]`` (m/s, rad/s, base frame), axis by axis:

    law = make_law(cfg.law)                # cfg.law: LawParams
    twist_base = law(wrench_base, dt)      # dt: seconds since the previous call (> 0)
    law.reset()                            # forget internal state (after a fault, on re-arm)

The input may be any sequence of six numbers (a numpy array, a tuple); the output is a new
float64 numpy array of shape (6,). NaN/inf inputs propagate to the output (the safety supervisor
catches them); a law never raises on them. Stateless laws ignore ``dt``.

Laws (``LawParams.kind``):

* ``deadband`` — the seed's piecewise-linear law (SPEC §3.6 eq. 10), per axis
  ``v = 0`` if ``|F| <= eta`` else ``v = sgn(F)·alpha·(|F| - eta)``.
* ``sigmoid`` — the Finocchi-style comparison law (SPEC §3.6). Two documented forms:
  ``logistic`` (default): ``v = sgn(F)·v_max·(s((|F| - c)/w) - s(-c/w)) / (1 - s(-c/w))`` with the
  logistic ``s(x) = 1/(1 + exp(-x))``, centre ``c`` and width ``w``. It is odd, continuous, zero at
  zero with a small slope there (a soft deadband: the non-linearity at the 0 m/s crossing the seed
  saw in its Fig. 21), monotone, and saturates at ``v_max`` — so it undershoots the linear law for
  large forces.  ``tanh``: ``v = v_max·tanh(F/scale)``.
* ``mass_damper`` — the ros2_control admittance form ``M dv/dt + D v = F`` per axis, with the
  damping ``D`` set directly and no stiffness. The wrench is held constant over each step (zero-order
  hold) and the ODE is integrated exactly: ``v_k = a v_{k-1} + (1 - a) F/D`` with ``a = exp(-dt D/M)``;
  its step response is ``F/D (1 - exp(-t D/M))`` at every sample, and the steady state is ``F/D``.

With ``angular_enabled = False`` the angular half of the twist is always zero.

Adding a law: one file here defining its parameter class (``*Params``, with ``F(default, source, **bounds)``),
the law (an :class:`AdmittanceLaw`), a ``build(params, angular_enabled)`` and
``register("law", name, params_cls, build)``; the package imports every module of its folder
(:func:`powersteer.core.registry.load_package`), so ``[law.<name>]`` and ``law.kind = "<name>"`` then
exist, and the bench and the command line list it.
"""

from __future__ import annotations

from pydantic import create_model, field_validator

from powersteer.core import registry

# isort: off
# the built-in laws, each module registering its law; this order is the registry's (and the bench's)
from powersteer.core.laws import deadband  # noqa: F401
from powersteer.core.laws import sigmoid  # noqa: F401
from powersteer.core.laws import mass_damper  # noqa: F401
# isort: on
# any other law module in this folder registers itself by being there (name order, after the built-ins)
registry.load_package(__name__, __path__)
from powersteer.core.laws.base import AdmittanceLaw
from powersteer.core.laws.deadband import DeadbandLaw, DeadbandParams
from powersteer.core.laws.mass_damper import MassDamperLaw, MassDamperParams
from powersteer.core.laws.sigmoid import SigmoidLaw, SigmoidParams
from powersteer.core.schema import F, Section

__all__ = [
    "AdmittanceLaw", "DeadbandLaw", "SigmoidLaw", "MassDamperLaw", "make_law", "LawParams",
    "DeadbandParams", "SigmoidParams", "MassDamperParams",
]


class _LawKind(Section):
    kind: str = F("deadband", "SPEC §3.6 eq. 10")

    @field_validator("kind")
    @classmethod
    def _registered(cls, v: str) -> str:
        return registry.check_name("law", v)


#: the ``law`` section: ``kind``, one sub-section per registered law (its parameter class), ``angular_enabled``
LawParams = create_model(
    "LawParams", __base__=_LawKind, __module__=__name__,
    **registry.section_fields("law"),
    angular_enabled=(bool, F(True, "torques map to angular velocity (SPEC §3.6)")),
)


def make_law(params: Section) -> AdmittanceLaw:
    """The law registered as ``params.kind``, built from its sub-section of the ``law`` parameters."""
    entry = registry.get("law", params.kind)
    return entry.build(registry.params_of(params, entry), params.angular_enabled)
