"""A law's response under mixed control rows: the rows reduced to 3x3 once per stage
phase, and each kind of law's solve of them (the laws call these from their
:meth:`~granjax.AbstractLaw.row_response`; the driver calls only the law).

A stage imposes three control rows on the increment ``z = (dsig, deps)`` and a zone
three constitutive rows:

    C z = [S  E] z = b(t)          (control, constant within a phase)
    D z = [A  B] z = 0             (zone: A dsig + B deps = 0)

Within a phase ``C`` is constant, so it is reduced once: ``z = P b + N w`` with
``C P = I`` and ``N`` an orthonormal basis of the null space of ``C``. A zone then
needs only the 3x3 system ``(D N) w = -D P b``, solved in closed form (Cramer, by cross
products): no LAPACK call inside the integrator, and everything fuses.

The unknowns are equilibrated first: the stress part is divided by a stiffness
``scale`` (kPa, ``|B|/|A|`` of the law's first zone at the phase's initial state), so
that stress and strain columns are of one size. ``det(D N)`` changes sign exactly where
the 6x6 mixed system is singular (``det[C; D] = det(D N) det[C; N^T]``, and the second
factor is a nonzero constant of the phase), so the undrained bifurcation is watched on
the 3x3 determinant; it is reported with the sign of the 6x6 determinant, scaled to
``[-1, 1]`` (columns, then rows of ``D N`` normalised).

A **rate law** (:class:`~granjax.laws._rate.AbstractRateLaw`, ``dsig = H(deps)``
nonlinear in ``deps``) has no zones: :func:`rate_response` solves the reduced system
``scale z_s(w) - H(deps(w)) = 0`` for the same three unknowns ``w``. Where the law names
its rate's structure (:class:`NormRate`: ``L deps + N |deps|``; :class:`PiecewiseRate`:
linear on each side of a plane) the solve is in closed form, differentiated as it
stands: with ``s = |deps|`` the rows are linear and ``z`` is affine in ``s``, so ``s``
is the root of a quadratic; a piecewise rate solves each side's linear rows and keeps
the side its solution lies on. Otherwise it is Newton's method, from the solution with
the law's linear part, with the exact tangent by automatic differentiation; its
derivatives come from the implicit function theorem (one Newton correction whose
matrix carries no derivative).
"""

from __future__ import annotations

import functools
import operator

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np



def _mv(A, x):
    """``A @ x`` for a small matrix, as a sum of its columns times ``x``'s entries.

    The zone solve's products are 3x6 and 6x3: as ``dot``s, XLA:CPU runs each as a
    kernel of its own, and under ``vmap`` as one tiny matrix product per lane (with a
    ``jnp.sum``, a YNNPACK reduction kernel where that is on). Written out, they are
    multiplies and adds that XLA fuses with their neighbours: a batched zone solve takes
    less than half the time per lane (``python -m benchmarks.kernels`` shows the kernels).
    """
    terms = [A[..., :, k] * x[..., None, k] for k in range(A.shape[-1])]
    return functools.reduce(operator.add, terms)


def _mm(A, B):
    """``A @ B`` for small matrices, written out as :func:`_mv`."""
    terms = [A[..., :, k, None] * B[..., None, k, :] for k in range(A.shape[-1])]
    return functools.reduce(operator.add, terms)


def _adjugate(M):
    """Columns of the adjugate of a 3x3 matrix (``M adj = det I``), by cross products."""
    return jnp.stack([jnp.cross(M[1], M[2]), jnp.cross(M[2], M[0]), jnp.cross(M[0], M[1])], axis=1)


def solve3(M, r):
    """``M^-1 r`` for 3x3 ``M`` by Cramer's rule, and ``det M`` (a polynomial: its
    derivative stays finite at singular matrices, which the implicit differentiation of
    the bifurcation event needs)."""
    adj = _adjugate(M)
    det = M[0, 0] * adj[0, 0] + M[0, 1] * adj[1, 0] + M[0, 2] * adj[2, 0]
    return _mv(adj, r) / det, det


def _inv3(M):
    adj = _adjugate(M)
    return adj / jnp.dot(M[0], adj[:, 0])


def _safe(x):
    return jnp.where(x > 0, x, 1.0)


def _equilibrated_solve(M, r):
    """``M^-1 r`` for a 3x3 ``M`` with its columns, then rows, scaled to unit norm first
    (closed form), and the scaled determinant of ``M``."""
    cn = _safe(jnp.linalg.norm(M, axis=0))
    Mc = M / cn[None, :]
    rn = _safe(jnp.linalg.norm(Mc, axis=1))
    u, det = solve3(Mc / rn[:, None], r / rn)
    return u / cn, det


class Reduction(eqx.Module):
    """The control rows of one phase, reduced: ``z = P b + N w`` (equilibrated units:
    ``z = (dsig / scale, deps)``)."""

    scale: jnp.ndarray  # kPa
    P: jnp.ndarray      # (6, 3): C P = I (rows of C normalised, folded into P)
    N: jnp.ndarray      # (6, 3): orthonormal basis of ker C
    sign: jnp.ndarray   # sign of det[C; N^T]: det[C; D] has the sign of det(D N) * sign
    #: per zone (in the law's order of entries): the sign of its determinant at the
    #: isotropic state of the phase's mean stress, or None. With it, ``det`` is reported
    #: relative to each zone's own regular sign, so that a change of zone is not taken
    #: for a singular point (``zone_reduction(..., reference=True)``).
    ref: jnp.ndarray | None = None


def zone_scale(A, B):
    """The stiffness (kPa) that makes stress and strain columns of one size: ``|B| / |A|``."""
    nA, nB = jnp.linalg.norm(A), jnp.linalg.norm(B)
    return jnp.where((nA > 0) & (nB > 0), nB / _safe(nA), 1.0)


def _null_basis(Pi):
    """Three orthonormal columns spanning the range of the rank-3 projector ``Pi``
    (Gram-Schmidt with column pivoting; any basis gives the same increments)."""
    cols = []
    for _ in range(3):
        norms = jnp.sum(Pi * Pi, axis=0)
        j = jnp.argmax(norms)
        u = Pi[:, j] / jnp.sqrt(norms[j])
        cols.append(u)
        Pi = Pi - jnp.outer(u, u @ Pi)
    return jnp.stack(cols, axis=1)


def reduce_rows(S, E, scale) -> Reduction:
    """Reduce the control rows ``S dsig + E deps = b`` (once per phase)."""
    C = jnp.concatenate([S * scale, E], axis=1)
    rn = _safe(jnp.linalg.norm(C, axis=1))
    Cn = C / rn[:, None]
    Ginv = _inv3(Cn @ Cn.T)
    Pn = Cn.T @ Ginv                                  # Cn Pn = I
    N = _null_basis(jnp.eye(6) - Pn @ Cn)
    sign = jnp.sign(jax.lax.stop_gradient(jnp.linalg.det(jnp.concatenate([Cn, N.T], axis=0))))
    return Reduction(scale=jnp.asarray(scale, dtype=float), P=Pn / rn[None, :], N=N, sign=sign)


def solve_zone(red: Reduction, A, B, b):
    """Increments ``(dsig, deps)`` of one zone ``A dsig + B deps = 0`` under the reduced
    control rows, and the scaled determinant of its mixed system."""
    D = jnp.concatenate([A * red.scale, B], axis=1)  # (3, 6)
    zp = _mv(red.P, b)
    u, det = _equilibrated_solve(_mm(D, red.N), -_mv(D, zp))
    z = zp + _mv(red.N, u)
    return z[:3] * red.scale, z[3:], det * red.sign


def _rows(a, index):
    """``a[index]`` for a static integer ``index``: slices, which XLA fuses, where indexing
    by an array is a gather (under ``vmap``, a kernel of its own)."""
    index = [int(i) for i in index]
    if index == list(range(len(index))):
        return a[: len(index)]
    return jnp.concatenate([a[i:i + 1] for i in index])


def _zones_in_force(law, params, sigma, v, x, before_switch):
    """The law's zones at a state; only :meth:`~granjax.AbstractLaw.zones_before_switch`
    where the phase watches a switch (``before_switch``, a boolean scalar)."""
    zones = law.zones(params, sigma, v, x)
    if law.max_switches:
        restricted = law.zones_before_switch(zones)
        zones = jax.tree_util.tree_map(lambda a, b_: jnp.where(before_switch, a, b_), restricted, zones)
    return zones


def _every_zone(law, params, red: Reduction, b, sigma, v, x, before_switch):
    """Every zone solved, and the choice: ``(entry, reported zone, n_admissible, dsig,
    deps, det)`` with one row of ``dsig``, ``deps``, ``det`` per entry of the law's zones."""
    zones = _zones_in_force(law, params, sigma, v, x, before_switch)
    # Entries of one zone id share (A, B) (the Zones contract): solve each system once.
    ids = None if zones.ids is None else np.asarray(zones.ids)
    if ids is None:
        first = inverse = np.arange(zones.A.shape[0])
    else:
        uniq, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    dsig, deps, det = jax.vmap(lambda A, B: solve_zone(red, A, B, b))(_rows(zones.A, first), _rows(zones.B, first))
    dsig, deps, det = _rows(dsig, inverse), _rows(deps, inverse), _rows(det, inverse)
    if red.ref is not None:
        det = det * red.ref
    crit = jnp.sum(zones.g_sig * dsig[:, None, :], axis=-1) + jnp.sum(zones.g_eps * deps[:, None, :], axis=-1)
    # the round-off scale of each condition, in its own units (a stress increment in kPa
    # must not swamp a strain condition)
    size = (jnp.linalg.norm(zones.g_sig, axis=-1) * jnp.linalg.norm(dsig, axis=-1)[:, None]
            + jnp.linalg.norm(zones.g_eps, axis=-1) * jnp.linalg.norm(deps, axis=-1)[:, None])
    admissible = jnp.all(crit >= -1e-10 * size, axis=-1)
    if zones.active is not None:
        admissible = admissible & zones.active
    if ids is None:
        n_adm = jnp.sum(admissible)
    else:
        n_adm = sum(jnp.any(admissible[ids == i]) for i in uniq).astype(int)
    entry = jnp.where(n_adm > 0, jnp.argmax(admissible), jnp.argmax(jnp.min(crit, axis=-1)))
    reported = entry if zones.ids is None else jnp.asarray(zones.ids)[entry]
    return entry, reported, n_adm, dsig, deps, det


@eqx.filter_custom_jvp
def _zone_response(law, params, red, b, sigma, v, x, before_switch):
    entry, reported, n_adm, dsig, deps, det = _every_zone(law, params, red, b, sigma, v, x, before_switch)
    return dsig[entry], deps[entry], reported, n_adm, det[entry]


@_zone_response.def_jvp
def _zone_response_jvp(primals, tangents):
    """The chosen zone's solve differentiated alone: the choice is a discrete decision
    (no derivative), so the other zones' solves carry no tangents."""
    law, params, red, b, sigma, v, x, before_switch = primals
    entry, reported, n_adm, _, _, _ = _every_zone(*primals)

    def chosen(law, params, red, b, sigma, v, x):
        zones = _zones_in_force(law, params, sigma, v, x, before_switch)
        dsig, deps, det = solve_zone(red, zones.A[entry], zones.B[entry], b)
        return dsig, deps, det if red.ref is None else det * red.ref[entry]

    (dsig, deps, det), (t_dsig, t_deps, t_det) = eqx.filter_jvp(
        chosen, (law, params, red, b, sigma, v, x), tuple(tangents[:7]))
    return (dsig, deps, reported, n_adm, det), (t_dsig, t_deps, None, None, t_det)


def zone_response(law, params, red: Reduction, b, sigma, v, x, before_switch=False):
    """Solve every zone under the reduced rows, pick the admissible one.

    ``before_switch`` (a boolean scalar): the phase watches the law's switch, so only
    :meth:`~granjax.AbstractLaw.zones_before_switch` are allowed.

    Returns ``(dsig, deps, zone, n_admissible, det)``: ``det`` is the scaled determinant
    of the chosen zone's mixed system, times the zone's reference sign if ``red`` has
    one (its sign change then marks a singular point of the zone in use, never a change
    of zone). Derivatives are the chosen zone's: the choice itself has none, so a
    derivative solves that zone's system alone (a custom JVP), not every zone's.
    """
    return _zone_response(law, params, red, b, sigma, v, x, jnp.asarray(before_switch))


def _rate_residual(law, red: Reduction, prepared, b, w):
    """``z_s(w) - H(deps(w)) / scale``: the rate law's rows, in ``z``'s units."""
    z = red.P @ b + red.N @ w
    return z[:3] - law.rate(prepared, z[3:]) / red.scale


def _linear_rows(red: Reduction, K):
    """``D = [I, -K / scale]``: the rows ``dsig = K deps`` in ``z``'s units."""
    return jnp.concatenate([jnp.eye(3), -K / red.scale], axis=1)


def newton(law, red: Reduction, prepared, b):
    """Newton's method on :func:`_rate_residual` (values only, no derivatives): from the
    solution with the law's linear part, then with the exact tangent, until the residual
    is below ``law.newton_rtol`` relative to the increment or ``law.newton_max_iter``
    iterations. Returns ``(w, residual, iterations)``."""
    D = _linear_rows(red, law.tangent_of(prepared))  # z_s - L deps / scale
    zp = red.P @ b
    w0, _ = _equilibrated_solve(D @ red.N, -(D @ zp))

    def resid(w):
        return _rate_residual(law, red, prepared, b, w)

    def cond(c):
        w, r, k = c
        return (k < law.newton_max_iter) & (jnp.linalg.norm(r) > law.newton_rtol * (jnp.linalg.norm(zp + red.N @ w)
                                                                                       + 1e-300))

    def body(c):
        w, r, k = c
        w = w + _equilibrated_solve(jax.jacfwd(resid)(w), -r)[0]
        return w, resid(w), k + 1

    return jax.lax.while_loop(cond, body, (w0, resid(w0), jnp.asarray(0)))


class NormRate(eqx.Module):
    """A rate ``dsig = L deps + N |deps|`` (the hypoplastic family's form): ``L`` a 3x3
    stiffness, ``N`` a 3-vector, both functions of the state only."""

    L: jnp.ndarray
    N: jnp.ndarray

    def __call__(self, deps):
        return self.L @ deps + self.N * safe_norm(deps)


class PiecewiseRate(eqx.Module):
    """A rate linear on each side of a plane through ``deps = 0``: ``dsig = K_plus deps``
    where ``g . deps > 0``, ``K_minus deps`` elsewhere (continuous across the plane:
    ``(K_plus - K_minus) = k g^T``). The intergranular strain's form, ``g`` its
    direction."""

    K_plus: jnp.ndarray
    K_minus: jnp.ndarray
    g: jnp.ndarray

    def __call__(self, deps):
        return jnp.where(self.g @ deps > 0, self.K_plus @ deps, self.K_minus @ deps)


def safe_norm(x):
    """``|x|`` with finite derivatives at ``x = 0`` (the double-where trick)."""
    s = jnp.sum(x * x)
    ok = s > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)


def _linear_solution(red: Reduction, K, b, extra=None):
    """The increments ``z = P b + N w`` of the rows ``dsig = K deps``
    (``D z = 0``, ``D = [I, -K / scale]``), and ``D N`` (their Jacobian in ``w``). With
    ``extra`` (a 3-vector ``r``), also the increments per unit of ``s`` of
    ``D z = r s`` (the solution is affine in ``s``)."""
    D = _linear_rows(red, K)
    zp = red.P @ b
    DN = D @ red.N
    z0 = zp + red.N @ _equilibrated_solve(DN, -(D @ zp))[0]
    if extra is None:
        return z0, DN
    return z0, red.N @ _equilibrated_solve(DN, extra)[0], DN


def norm_rate_increments(red: Reduction, form: NormRate, b):
    """``(z, ok, J)`` of ``dsig = L deps + N |deps|`` under the reduced rows, in closed
    form: with ``s = |deps|`` the rows are linear, ``z = z0 + z1 s``, and ``s = |a + c s|``
    (``a``, ``c`` the strain parts of ``z0``, ``z1``) is the quadratic
    ``(1 - c.c) s^2 - 2 (a.c) s - a.a = 0``, whose one nonnegative root (``|c| < 1``) or
    smaller one (``|c| > 1``, where two may exist) is taken. ``ok``: a root exists.
    ``J``: the rows' Jacobian in ``w`` at the solution (its determinant is reported)."""
    z0, z1, DN = _linear_solution(red, form.L, b, form.N / red.scale)
    a, c = z0[3:], z1[3:]
    A = 1.0 - c @ c
    beta = a @ c
    aa = a @ a
    disc = beta * beta + A * aa
    root = jnp.where(disc > 0, jnp.sqrt(jnp.where(disc > 0, disc, 1.0)), 0.0)
    # the two forms of one root, each free of cancellation on its side of beta = 0
    big = beta + root
    small = root - beta
    s_pos = big / jnp.where(A > 0, A, 1.0)
    s_neg = aa / jnp.where(small > 0, small, 1.0)
    s = jnp.where(aa > 0, jnp.where(beta >= 0, s_pos, s_neg), 0.0)
    ok = (aa == 0) | jnp.where(beta >= 0, A > 0, (disc >= 0) & (small > 0))
    z = z0 + z1 * s
    deps = z[3:]
    n = safe_norm(deps)
    e_hat = deps / jnp.where(n > 0, n, 1.0)
    J = DN - jnp.outer(form.N / red.scale, e_hat @ red.N[3:])
    return z, ok & jnp.all(jnp.isfinite(z)), J


def piecewise_rate_increments(red: Reduction, form: PiecewiseRate, b):
    """``(z, ok, J)`` of a :class:`PiecewiseRate` under the reduced rows: each side's
    linear rows solved, the side whose solution lies on it taken (``g . deps > 0`` first,
    as the rate itself decides on the plane). ``ok``: one side's solution lies on it."""
    z_plus, J_plus = _linear_solution(red, form.K_plus, b)
    z_minus, J_minus = _linear_solution(red, form.K_minus, b)
    plus = form.g @ z_plus[3:] > 0
    # on the plane both sides give one increment; round-off may put it on either side
    tol = 1e-10 * safe_norm(form.g) * safe_norm(z_minus[3:])
    minus = form.g @ z_minus[3:] <= tol
    z = jnp.where(plus, z_plus, z_minus)
    J = jnp.where(plus, J_plus, J_minus)
    return z, (plus | minus) & jnp.all(jnp.isfinite(z)), J


def rate_response(law, params, red: Reduction, b, sigma, v, x):
    """Increments of a rate law ``dsig = H(deps)`` under the reduced control rows: in
    closed form where the law's :meth:`~granjax.laws._rate.AbstractRateLaw.rate_form`
    gives a :class:`NormRate` or a :class:`PiecewiseRate`, by Newton's method
    (:func:`newton_rate_response`) otherwise."""
    prepared = law.prepare(params, sigma, v, x)  # the state's part, once per right-hand side
    form = law.rate_form(prepared)
    if form is None:
        return newton_rate_response(law, red, prepared, b)
    if isinstance(form, NormRate):
        solve = norm_rate_increments
    elif isinstance(form, PiecewiseRate):
        solve = piecewise_rate_increments
    else:
        raise TypeError(f"law {law.name!r}: rate_form returned a {type(form).__name__}; expected a "
                        "granjax.NormRate, a granjax.PiecewiseRate or None (Newton's method)")
    z, ok, J = solve(red, form, b)
    det = _equilibrated_solve(J, jnp.zeros(3))[1]
    return z[:3] * red.scale, z[3:], jnp.asarray(0), ok.astype(int), det * red.sign


def newton_rate_response(law, red: Reduction, prepared, b):
    """Increments of a rate law ``dsig = H(deps)`` under the reduced control rows, by
    Newton's method (``prepared``: the law's :meth:`prepare` output at the state).

    Newton's method on ``R(w) = z_s(w) - H(deps(w)) / scale`` (``z = P b + N w``, the
    stress part ``z_s`` in units of ``scale``): the first iterate solves the rows with
    the law's linear part :meth:`~granjax.laws._rate.AbstractRateLaw.tangent_guess`,
    later ones use the exact tangent ``dR/dw``. The loop runs on values without
    derivatives; one last correction ``w = w* - J(w*)^-1 R(w*)``, with ``J`` held
    constant, carries the implicit function theorem's derivatives
    ``dw/dtheta = -J^-1 dR/dtheta``.

    Returns ``(dsig, deps, zone, n_admissible, det)`` as :func:`zone_response` does:
    zone 0, ``n_admissible`` 1 where Newton converged (0 stops the phase with
    ``Status.NOT_CONVERGED``), ``det`` the scaled determinant of ``J`` at the solution.
    """
    scale = red.scale
    sg = jax.lax.stop_gradient
    fixed = sg(prepared)

    def resid(w, prepared, b):
        return _rate_residual(law, red, prepared, b, w)

    b0 = sg(b)
    w, r, _ = newton(law, red, fixed, b0)
    w = sg(w)
    J = sg(jax.jacfwd(resid)(w, fixed, b0))
    size = jnp.linalg.norm(red.P @ b0 + red.N @ w) + 1e-300
    converged = jnp.all(jnp.isfinite(r)) & (jnp.linalg.norm(r) <= 1e3 * law.newton_rtol * size)
    dw, det = _equilibrated_solve(J, -resid(w, prepared, b))
    z = red.P @ b + red.N @ (w + dw)
    return z[:3] * scale, z[3:], jnp.asarray(0), converged.astype(int), det * red.sign


def zone_reduction(law, params, S, E, sigma, v, x, reference=False) -> Reduction:
    """The reduction of rows ``S, E`` with the scale of a zone law's first zone at a state.

    ``reference=True`` adds each zone's reference sign: the sign of its determinant
    under these rows at the isotropic state ``(p, p, p)`` of the same ``v, x`` (a
    loading zone's regular side: ``nu < 1/2`` in compression, ``nu_ext > 1/2`` in
    extension, for the Evesque laws)."""
    zones = law.zones(params, sigma, v, x)
    red = reduce_rows(S, E, zone_scale(zones.A[0], zones.B[0]))
    if not reference:
        return red
    iso = law.zones(params, jnp.full_like(sigma, jnp.mean(sigma)), v, x)
    det = jax.vmap(lambda A, B: solve_zone(red, A, B, jnp.zeros(3))[2])(iso.A, iso.B)
    ref = jax.lax.stop_gradient(jnp.where(det < 0, -1.0, 1.0))
    return eqx.tree_at(lambda r: r.ref, red, ref, is_leaf=lambda a: a is None)


def rate_reduction(law, params, S, E, sigma, v, x) -> Reduction:
    """The reduction of rows ``S, E`` with the scale of a rate law's linear part (it has
    no zones, so no reference signs)."""
    L = law.tangent_guess(params, sigma, v, x)
    return reduce_rows(S, E, zone_scale(jnp.eye(3), -L))
