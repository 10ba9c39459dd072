"""Pseudo-Poisson-ratio laws ``nu(sigma)``.

In a drained test at constant ``s3`` the isotropic law (Eq. 2) gives
``depsv/deps1 = 1 - 2 nu`` and so the dilatancy ``K = -depsv/deps1 = 2 nu - 1``. Any
stress-dilatancy law ``s1 - s3 (1 + K) = D(s1, s3, K)`` (points ii-iv of the paper)
then fixes ``nu = (1 + K) / 2``.

**Sign of Eq. (3).** The printed Eq. (3), ``nu = 1 - s1 / (2 (1+M) s2)``, flips the
sign of K: it would make the sample dilate at the isotropic origin (against the paper's
point i) and does not give the oedometric Jaky result the paper reports. granjax
implements the sign-consistent law ``nu = s1 / (2 (1+M) s3)``.
"""

from __future__ import annotations

from typing import Callable, ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._conventions import M_triaxial
from ._stiffness import state_parameter
from ._parameters import BETA_HI, BETA_LO, CSL_GAMMA, CSL_LAM, M_D, P_REF, ROWE_M, X_BREAK, user_parameters


class AbstractNuLaw(eqx.Module):
    """``nu(params, sigma)``; ``characteristic_ratio(params)`` is ``s1/s3`` where ``nu = 1/2``."""

    #: Whether ``nu = 1/2`` at one stress ratio whatever the state (the undrained
    #: characteristic rule follows that ratio; False: the rule does not apply).
    fixed_characteristic: ClassVar[bool] = True

    def parameters(self) -> tuple:
        """The nu-law's :class:`~granjax.laws._parameters.Parameter` records."""
        return (ROWE_M,)

    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters())

    def check_values(self, law_name, params) -> None:
        """Constraints between parameters (each one's own domain is the table's)."""

    def nu(self, params, sigma):
        raise NotImplementedError

    def nu_state(self, params, sigma, v):
        """``nu`` at a state of specific volume ``v`` (what the laws' zones call). The
        shipped laws but :class:`StateRowe` depend on the stresses only."""
        del v
        return self.nu(params, sigma)

    def characteristic_ratio(self, params):
        return 1.0 + params["M"]


class Rowe(AbstractNuLaw):
    """Rowe's law in its sign-consistent form: ``nu = s1 / (2 (1+M) s3)``.

    From ``s1/s3 = (1+M)(1+K)`` and ``K = 2 nu - 1``.
    ``nu = 1/2`` at the characteristic state ``s1/s3 = 1+M``; at the isotropic origin
    ``depsv/deps1 = 1 - 2 nu = M/(1+M)`` whatever ``s3`` and density (point v).
    """

    def nu(self, params, sigma):
        return sigma[0] / (2.0 * (1.0 + params["M"]) * sigma[2])


class StateRowe(Rowe):
    """Rowe's law with a state-dependent zero-dilatancy ratio (after Li & Dafalias 2000):

        nu = r / (2 r_d),   r = s1/s3,   r_d = 1 + M exp(m_d psi),
        psi = v - Gamma + lam ln(p/p_ref)   (the critical state line of DensityStiffness).

    On the critical state line (``psi = 0``) it is :class:`Rowe`. A dense sample
    (``psi < 0``) stops contracting below ``1 + M`` (its phase transformation comes
    before the characteristic ratio), a loose one (``psi > 0``) goes on contracting past
    it, so that a loose drained sample reaches the critical state instead of stopping on
    ``s1/s3 = 1 + M`` above the critical state line (``granjax paper``,
    ``hvorslev_loose_side``). ``m_d = 0`` is Rowe.

    What it changes (docs/physics.md): the dilatancy at the isotropic origin,
    ``1 - 1/r_d(psi)``, depends on density (the paper's point v holds on the critical
    state line only); the zero-dilatancy state is ``s1/s3 = r_d(psi)``, so the undrained
    singular point of a sample at ``psi0`` is at ``r_d(psi0)``, and on the undrained path
    past it the zero-dilatancy ratio moves with ``p``, so the paper's ``characteristic`` rule
    (follow the fixed ratio reached) does not apply: undrained stages continue
    ``through`` (``fixed_characteristic = False``; column ``branch`` = 2 past the point). What it keeps: the critical state ``s1/s3 = 1 + M`` at
    ``psi = 0``, and every response of a state on the critical state line.

    :meth:`nu` without a state is Rowe's, the value on the critical state line.
    """

    fixed_characteristic: ClassVar[bool] = False

    def parameters(self):
        return (ROWE_M, M_D, CSL_GAMMA, CSL_LAM, P_REF)

    def zero_dilatancy_ratio(self, params, sigma, v):
        """``r_d = 1 + M exp(m_d psi)``."""
        return 1.0 + params["M"] * jnp.exp(params["m_d"] * state_parameter(params, sigma, v))

    def nu_state(self, params, sigma, v):
        return sigma[0] / (2.0 * self.zero_dilatancy_ratio(params, sigma, v) * sigma[2])


def rowe_dissipation(params, s1, s3, K):
    """Rowe: ``D = M s3 (1 + K)`` (paper, point iv)."""
    return params["M"] * s3 * (1.0 + K)


def schofield_wroth_dissipation(params, s1, s3, K):
    """Schofield-Wroth: ``D = (M''/3)(s1 + 2 s3)(1 + K/3)``, ``M'' = 3M/(M+3)``."""
    return M_triaxial(params["M"]) / 3.0 * (s1 + 2.0 * s3) * (1.0 + K / 3.0)


class Dissipation(AbstractNuLaw):
    """``nu`` from a dissipation function ``D(params, s1, s3, K)``.

    Solves ``s1 - s3 (1 + K) - D(s1, s3, K) = 0`` for ``K`` with Newton's method
    (optimistix, differentiable through the implicit function theorem) and returns
    ``nu = (1 + K)/2``. The characteristic state is where the solution is ``K = 0``:
    ``s1 - s3 = D(s1, s3, 0)``; for the shipped functions it is ``s1/s3 = 1 + M``.
    """

    D: Callable = eqx.field(static=True)
    names: tuple = eqx.field(static=True, default=("M",))
    rtol: float = eqx.field(static=True, default=1e-13)

    def parameters(self):
        return user_parameters(self.names)

    def dilatancy(self, params, sigma):
        s1, s3 = sigma[0], sigma[2]

        def residual(K, _):
            return (s1 - s3 * (1.0 + K) - self.D(params, s1, s3, K)) / s3

        import optimistix as optx  # imported where traced (granjax.driver._phase says why)

        solver = optx.Newton(rtol=self.rtol, atol=self.rtol)
        sol = optx.root_find(residual, solver, jnp.asarray(0.0, dtype=sigma.dtype), max_steps=64, throw=False)
        return sol.value

    def nu(self, params, sigma):
        return 0.5 * (1.0 + self.dilatancy(params, sigma))


def schofield_wroth() -> Dissipation:
    """The Schofield-Wroth stress-dilatancy law as a :class:`Dissipation` nu-law."""
    return Dissipation(D=schofield_wroth_dissipation)


def rowe_by_dissipation() -> Dissipation:
    """Rowe's law through the generic dissipation solve (equal to :class:`Rowe`)."""
    return Dissipation(D=rowe_dissipation)


class PowerNu(AbstractNuLaw):
    """A flexible monotone law that keeps ``nu = 1/2`` at the characteristic state.

    With ``x = s3/s1`` and ``x_c = 1/(1+M)``:
    ``nu = 1/2 (x_c / x) ** beta`` with ``beta = beta_hi`` between the isotropic state
    and the characteristic state (``x > x_c``) and ``beta = beta_lo`` beyond it.
    Both exponents positive make ``nu`` decrease monotonically with ``x``; Rowe is
    ``beta_lo = beta_hi = 1``. ``beta_hi`` sets the dilatancy at the origin,
    ``1 - 2 nu(1) = 1 - x_c**beta_hi`` (the paper's remark 2: Hostun sand leaves Rowe for
    ``0.6 < s3/s1 < 1``).
    """

    def parameters(self):
        return (ROWE_M, BETA_LO, BETA_HI)

    def nu(self, params, sigma):
        xc = 1.0 / (1.0 + params["M"])
        x = sigma[2] / sigma[0]
        beta = jnp.where(x > xc, params["beta_hi"], params["beta_lo"])
        return 0.5 * jnp.exp(beta * jnp.log(xc / x))


class BrokenRowe(AbstractNuLaw):
    """Rowe's law below a break ratio, a power-law deviation above it (the paper's remark 2:
    Hostun sand leaves Rowe for ``0.6 < s3/s1 < 1`` and follows it below 0.6).

    With ``x = s3/s1``: ``nu = nu_R(x) = 1 / (2 (1+M) x)`` for ``x <= x_break`` and
    ``nu = nu_R(x_break) (x_break / x) ** beta_hi`` above (continuous at the break;
    ``beta_hi = 1`` is Rowe everywhere). The characteristic state stays ``s1/s3 = 1 + M``
    while ``x_break >= 1/(1+M)``; the dilatancy at the origin becomes
    ``1 - 2 nu_R(x_break) x_break ** beta_hi``. Because the oedometric asymptote
    ``K0 = (1 + sqrt(9 + 8M)) / (4 (1+M))`` lies below the break (0.5 at M = 2 for a
    break at 0.6), it is Rowe's whatever ``beta_hi`` (the paper's conclusion)."""

    def parameters(self):
        return (ROWE_M, BETA_HI, X_BREAK)

    def check_values(self, law_name, params):
        xb, M = np.asarray(params["x_break"], dtype=float), np.asarray(params["M"], dtype=float)
        if not np.all(xb >= 1.0 / (1.0 + M)):
            raise ValueError(
                f"law {law_name!r}: parameter x_break = {params['x_break']} must be in [1/(1+M), 1) "
                f"= [{float(np.min(1.0 / (1.0 + M))):.4g}, 1): the characteristic state s1/s3 = 1 + M must "
                "lie where Rowe's law holds")

    def nu(self, params, sigma):
        x = sigma[2] / sigma[0]
        xb = params["x_break"]
        rowe = 0.5 / ((1.0 + params["M"]) * x)
        at_break = 0.5 / ((1.0 + params["M"]) * xb)
        return jnp.where(x <= xb, rowe, at_break * jnp.exp(params["beta_hi"] * jnp.log(xb / x)))


class CallableNu(AbstractNuLaw):
    """A user nu-law: ``fn(params, sigma) -> nu`` (a function or an equinox module).

    ``names`` lists the entries of ``params`` it needs; ``ratio`` returns the
    characteristic ratio ``s1/s3`` (default ``1 + M``), used by the undrained
    bifurcation rule.
    """

    fn: Callable = eqx.field(static=True)
    names: tuple = eqx.field(static=True, default=("M",))
    ratio: Callable | None = eqx.field(static=True, default=None)

    def parameters(self):
        return user_parameters(self.names)

    def nu(self, params, sigma):
        return self.fn(params, sigma)

    def characteristic_ratio(self, params):
        if self.ratio is None:
            return 1.0 + params["M"]
        return self.ratio(params)


def dilatancy_at_origin(nu_law: AbstractNuLaw, params, p=100.0):
    """``depsv/deps1 = 1 - 2 nu`` at an isotropic state (drained, constant s3)."""
    sigma = jnp.full((3,), p, dtype=jnp.result_type(float))
    return 1.0 - 2.0 * nu_law.nu(params, sigma)
