"""The one convention of granjax, and the invariants built on it.

* **Compression positive** for stresses and strains (soil mechanics); stresses are
  effective stresses.
* **Principal components** in fixed principal directions: ``sigma = (s1, s2, s3)``,
  ``eps = (e1, e2, e3)``; axis 1 is the axial direction; axisymmetric tests have
  ``s2 = s3`` and ``e2 = e3``.
* **Invariants**: ``p = (s1 + s2 + s3) / 3``; ``q = s1 - s3`` in axisymmetric tests
  (signed, negative in extension) and ``q = sqrt(((s1-s2)^2 + (s2-s3)^2 + (s3-s1)^2)/2)``
  for true-triaxial output; ``eta = q / p``; ``r = s1 / s3``; ``epsv = e1 + e2 + e3``;
  ``epsq = 2/3 (e1 - e3)`` (axisymmetric) or the generalised deviatoric strain
  ``sqrt(2/9 [(e1-e2)^2 + (e2-e3)^2 + (e3-e1)^2])`` (true triaxial).
* **Strains** are accumulated increments (logarithmic strain); the specific volume
  ``v = 1 + e`` obeys ``dv = -v depsv``. Readers convert engineering strain on input.
* **Units**: kPa and dimensionless strain inside; conversion happens only at the edges
  (readers and writers).
* **Dilatancy** ``K = -depsv / deps1`` (positive when the sample dilates).

Everything inside the package uses these definitions and nothing else.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

ONES = (1.0, 1.0, 1.0)


def _xp(a):
    """NumPy for NumPy arrays (a trajectory's host columns: no eager jax op), else jax."""
    return np if isinstance(a, np.ndarray) else jnp


def mean_stress(sigma):
    """``p = (s1 + s2 + s3) / 3``."""
    return _xp(sigma).sum(sigma, axis=-1) / 3.0


def safe_sqrt(x):
    """``sqrt(x)`` with a finite (zero) gradient at ``x = 0`` (optax's double-where)."""
    positive = x > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def deviator_axisymmetric(sigma):
    """Signed ``q = s1 - s3`` (negative in extension)."""
    return sigma[..., 0] - sigma[..., 2]


def deviator_mises(sigma):
    """``q = sqrt(((s1-s2)^2 + (s2-s3)^2 + (s3-s1)^2) / 2)``, gradient-safe at q = 0."""
    s1, s2, s3 = sigma[..., 0], sigma[..., 1], sigma[..., 2]
    return safe_sqrt(0.5 * ((s1 - s2) ** 2 + (s2 - s3) ** 2 + (s3 - s1) ** 2))


def deviator(sigma, kind: str = "axisymmetric"):
    """``q`` in the requested convention (``"axisymmetric"`` or ``"mises"``)."""
    if kind == "axisymmetric":
        return deviator_axisymmetric(sigma)
    if kind == "mises":
        return deviator_mises(sigma)
    raise ValueError(f"q kind must be 'axisymmetric' or 'mises', got {kind!r}")


def volumetric_strain(eps):
    """``epsv = e1 + e2 + e3``."""
    return _xp(eps).sum(eps, axis=-1)


def deviatoric_strain(eps, kind: str = "axisymmetric"):
    """``epsq = 2/3 (e1 - e3)`` or the generalised (true triaxial) deviatoric strain."""
    e1, e2, e3 = eps[..., 0], eps[..., 1], eps[..., 2]
    if kind == "axisymmetric":
        return 2.0 / 3.0 * (e1 - e3)
    if kind == "mises":
        return safe_sqrt(2.0 / 9.0 * ((e1 - e2) ** 2 + (e2 - e3) ** 2 + (e3 - e1) ** 2))
    raise ValueError(f"q kind must be 'axisymmetric' or 'mises', got {kind!r}")


def principal_descending(sigma):
    """The three principal values, largest first: ``jnp.sort(sigma)[::-1]`` by selects.

    The same values (each entry is one of the inputs, with that input's tangent), by a
    few selects that XLA fuses with their neighbours instead of a sort kernel: under
    ``vmap`` the sort was 12 % of a batched drained path's time."""
    a, b, c = sigma[..., 0], sigma[..., 1], sigma[..., 2]
    hi = jnp.where(a >= b, jnp.where(a >= c, a, c), jnp.where(b >= c, b, c))
    lo = jnp.where(a < b, jnp.where(a < c, a, c), jnp.where(b < c, b, c))
    a_mid = ((b <= a) & (a <= c)) | ((c <= a) & (a <= b))
    b_mid = ((a <= b) & (b <= c)) | ((c <= b) & (b <= a))
    mid = jnp.where(a_mid, a, jnp.where(b_mid, b, c))
    return jnp.stack([hi, mid, lo], axis=-1)


def stress_ratio(sigma):
    """``r = s1 / s3``."""
    return sigma[..., 0] / sigma[..., 2]


def rowe_M_from_phi(phi_deg):
    """Rowe's ``1 + M = tan^2(pi/4 + phi/2) = (1 + sin phi) / (1 - sin phi)``."""
    s = jnp.sin(jnp.deg2rad(phi_deg))
    return (1.0 + s) / (1.0 - s) - 1.0


def phi_from_rowe_M(M):
    """Inverse of :func:`rowe_M_from_phi`, in degrees."""
    return jnp.rad2deg(jnp.arcsin(M / (M + 2.0)))


def M_triaxial(M):
    """``M'' = 3M / (3 + M)``: the stress ratio q/p of the characteristic state."""
    return 3.0 * M / (3.0 + M)


def M_rowe_from_triaxial(M2):
    """Inverse of :func:`M_triaxial`: ``M = 3M'' / (3 - M'')``."""
    return 3.0 * M2 / (3.0 - M2)
