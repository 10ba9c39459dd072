"""Stiffness laws ``E = 1/C0`` for the Evesque zones.

The paper leaves the compliance ``C0`` to be read off the drained test. The laws
return the tangent stiffness ``E = 1/C0`` (kPa), which may pass through zero (the peak)
and become negative (softening): the zone is written in stiffness form
``N(nu) dsig - E deps = 0`` so that ``E = 0`` is representable.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax.numpy as jnp

from .._conventions import mean_stress
from ._parameters import A_E, CSL_GAMMA, CSL_LAM, E_REF, K_E, K_P, K_RES, N_EXP, P_REF, ROWE_M, user_parameters


class AbstractStiffness(eqx.Module):
    def parameters(self) -> tuple:
        """The stiffness law's :class:`~granjax.laws._parameters.Parameter` records."""
        return ()

    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters())

    def stiffness(self, params, sigma, v):
        """Tangent stiffness ``E = 1/C0`` of the loading zone (kPa)."""
        raise NotImplementedError

    def reference(self, params, sigma, v):
        """The pressure-dependent scale ``E_ref (s3/p_ref)^n`` (used by the unloading zone)."""
        raise NotImplementedError


class PowerStiffness(AbstractStiffness):
    """``E = E_ref (s3/p_ref)^n``: no peak, no density dependence (the paper's ideal law)."""

    def parameters(self):
        return (E_REF, N_EXP, P_REF)

    def reference(self, params, sigma, v):
        return params["E_ref"] * (sigma[2] / params["p_ref"]) ** params["n"]

    def stiffness(self, params, sigma, v):
        return self.reference(params, sigma, v)


def critical_specific_volume(params, p):
    """Critical state line ``v_cs = Gamma - lam ln(p/p_ref)``."""
    return params["Gamma"] - params["lam"] * jnp.log(p / params["p_ref"])


def state_parameter(params, sigma, v):
    """Been & Jefferies' state parameter ``psi = v - v_cs(p)`` (negative when dense)."""
    return v - critical_specific_volume(params, mean_stress(sigma))


class DensityStiffness(AbstractStiffness):
    """Peak, softening and critical state from density.

    ``E = E_ref (s3/p_ref)^n (r_p - r) / (r_p - 1)`` with ``r = s1/s3``,
    ``r_p = 1 + M exp(-k_p psi)`` and ``psi = v - Gamma + lam ln(p/p_ref)``.
    Dense samples (``psi < 0``) have ``r_p > 1 + M``: they peak above the
    characteristic state, dilate, and soften towards ``psi = 0, r = 1 + M``. ``E = 0``
    at ``r = r_p``.

    Loose samples (``psi > 0``) have ``r_p < 1 + M``: there ``r_p`` is a knee, not a peak.
    Past it the stiffness keeps a residual fraction ``k_res`` of the characteristic
    state's form, ``E >= k_res E_ref (s3/p_ref)^n (1 + M - r) / M``, so the sample goes
    on hardening and contracting (``nu < 1/2``) until ``psi = 0, r = 1 + M``, the critical
    state (drained), or up to the line ``q = M'' p`` at constant ``p`` (undrained, where
    ``v`` and so ``psi`` are fixed). ``k_res = 0`` is the law without the residual term, under which
    a loose undrained sample stalled at ``E = 0`` below the line (e0 = 0.95, p0 = 100:
    ``eta = 1.064 < M'' = 1.2`` from ``eps1 = 4 %`` to 20 %), against the paper. The
    expression is continuous at ``psi = 0`` (``r_p = 1 + M``, where both forms agree) and
    leaves dense samples and every state below the knee unchanged.
    """

    def parameters(self):
        return (E_REF, N_EXP, P_REF, CSL_GAMMA, CSL_LAM, K_P, ROWE_M, K_RES)

    def reference(self, params, sigma, v):
        return params["E_ref"] * (sigma[2] / params["p_ref"]) ** params["n"]

    def peak_ratio(self, params, sigma, v):
        psi = state_parameter(params, sigma, v)
        return 1.0 + params["M"] * jnp.exp(-params["k_p"] * psi)

    def shape(self, params, y):
        """The stiffness's fraction of its scale at ``y = (r_p - r)/(r_p - 1)`` (1 at the
        isotropic state, 0 at the peak): ``y``."""
        return y

    def stiffness(self, params, sigma, v):
        rp = self.peak_ratio(params, sigma, v)
        r = sigma[0] / sigma[2]
        shape = self.shape(params, (rp - r) / (rp - 1.0))
        residual = params["k_res"] * (1.0 + params["M"] - r) / params["M"]
        loose = rp < 1.0 + params["M"]
        return self.reference(params, sigma, v) * jnp.where(loose, jnp.maximum(shape, residual), shape)


def signed_power(y, a):
    """``y |y|^(a - 1)`` for ``a >= 1``, with finite derivatives in ``y`` and ``a`` at
    ``y = 0`` (where ``|y|^(a-1)`` would give ``0 * log 0`` in the derivative in ``a``)."""
    return y * jnp.exp((a - 1.0) * jnp.log(jnp.maximum(jnp.abs(y), 1e-300)))


class HyperbolicStiffness(DensityStiffness):
    """The density law with a curved approach to the peak and a void ratio dependence
    (docs/physics.md):

        E = E_ref (s3/p_ref)^n exp(-k_E (v - Gamma)) y |y|^(a_E - 1),
        y = (r_p - r)/(r_p - 1),   r_p = 1 + M exp(-k_p psi),

    with :class:`DensityStiffness`'s loose residual ``k_res`` (scaled alike).

    ``a_E = 2`` is Duncan & Chang's tangent stiffness ``E_i (1 - q/q_f)^2`` (Kondner's
    hyperbola ``q = eps1 / (1/E_i + eps1/q_f)`` when ``r_p`` is fixed): the stiffness falls
    fast at first and the peak is approached slowly, where the linear form (``a_E = 1``)
    approaches it exponentially, too stiff in the middle of a test and too round at its
    end. ``k_E > 0`` makes denser samples stiffer at the same pressure (as Hardin's void
    ratio function does for the small-strain modulus); it is written in ``v - Gamma``, not
    in ``psi``, so that it does not change the pressure exponent ``n``. The scale
    (:meth:`reference`, also the unloading zone's) carries it.

    What it changes: only ``C0``, so the loading zone's direction of strain, ``nu``, is the
    nu-law's, and with it the characteristic state (``nu = 1/2`` at ``r = 1 + M``), the
    undrained singular point and its rule, and the oedometric asymptote ``K0``. The peak
    (``E = 0`` at ``r = r_p``) and the critical state (``psi = 0, r = 1 + M``) are where
    they were. ``a_E = 1, k_E = 0`` is :class:`DensityStiffness`.
    """

    def parameters(self):
        return super().parameters() + (A_E, K_E)

    def reference(self, params, sigma, v):
        return super().reference(params, sigma, v) * jnp.exp(-params["k_E"] * (v - params["Gamma"]))

    def shape(self, params, y):
        return signed_power(y, params["a_E"])


class CallableStiffness(AbstractStiffness):
    """A user stiffness ``fn(params, sigma, v) -> E``; ``names`` lists its parameters."""

    fn: Callable = eqx.field(static=True)
    names: tuple = eqx.field(static=True, default=())
    ref: Callable | None = eqx.field(static=True, default=None)

    def parameters(self):
        return user_parameters(self.names)

    def stiffness(self, params, sigma, v):
        return self.fn(params, sigma, v)

    def reference(self, params, sigma, v):
        if self.ref is None:
            return jnp.abs(self.fn(params, sigma, v))
        return self.ref(params, sigma, v)
