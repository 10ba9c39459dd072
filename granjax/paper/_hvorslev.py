"""Hvorslev-Roscoe: how trajectories arrive at a critical state (paper p. 6).

The paper's argument: with two independent increments ``(dsig1, dsig3)`` the incremental
matrix maps the increments onto a plane of directions ``(dp, dq, dv)``; at the critical
state that matrix is "uniquely defined", so every trajectory arriving there is tangent to
one plane, and Hvorslev's (dense) and Roscoe's (loose) surfaces are one surface.

This module computes the pieces of that argument from a law's zones, so that the claim can
be checked rather than assumed:

- :func:`incremental_plane`: the plane of increments a zone allows at a state, as a unit
  normal in the scaled coordinates ``(p/scale, q/scale, v)``, with two independent
  increments (axisymmetric) or three (true triaxial, ``q = sqrt(3 J2)``);
- :func:`arrival_direction`: the direction in which a simulated trajectory reaches its end;
- :func:`drained_arrival_rowe`: the closed form of the drained arrival (isotropic law, Rowe's
  nu, :class:`~granjax.DensityStiffness`), the slow eigenvector of the flow linearised at the
  critical state.

At the critical state itself the Evesque zone is singular (``E = 0`` and ``nu = 1/2``):
``N(1/2) dsig = 0`` admits every isotropic stress increment and every strain increment, so
the plane there is ``dq = 0``, which no arriving trajectory follows. The tangent plane has
to be defined as the limit of :func:`incremental_plane` along the approach, and whether that
limit depends on the path is what ``granjax paper`` reports (``docs/physics.md``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..laws import critical_specific_volume

#: Two independent stress and strain increments: ``(d1, d3) -> (d1, d3, d3)``.
_AXISYMMETRIC = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])

#: A path "reaches" the critical state when it ends this close (scaled distance).
REACHED = 3e-3


def _grad_q(sigma):
    """``dq/dsigma`` of ``q = sqrt(3 J2)`` (``(1, -1/2, -1/2)`` on the compression axis)."""
    s = np.asarray(sigma, dtype=float)
    dev = s - s.mean()
    q = np.sqrt(1.5 * np.sum(dev**2))
    return 1.5 * dev / q if q > 0 else np.array([1.0, -0.5, -0.5])


def incremental_plane(law, params, sigma, v, x=None, scale=1.0, zone=0, axisymmetric=True):
    """The plane of ``(dp/scale, dq/scale, dv)`` that zone ``zone`` allows at a state.

    The zone's relation ``A dsig + B deps = 0`` (restricted to ``dsig2 = dsig3``,
    ``deps2 = deps3`` when ``axisymmetric``) leaves a subspace of increments; its image under
    ``(dsig, deps) -> (dp, dq, dv = -v tr deps)`` is, generically, a plane.

    Returns ``(normal, singular_values)``: the unit normal (sign: ``normal[2] >= 0``) and the
    singular values of the image, largest first; a third singular value far from zero
    (three independent increments) says the increments fill every direction and there is
    no plane at all.
    """
    sigma = np.asarray(sigma, dtype=float)
    if x is None:
        x = law.init_internal(params, jnp.asarray(sigma), v)
    z = law.zones(params, jnp.asarray(sigma), v, x)
    A, B = np.asarray(z.A[zone]), np.asarray(z.B[zone])
    Pm = _AXISYMMETRIC if axisymmetric else np.eye(3)
    K = np.hstack([A @ Pm, B @ Pm])
    _, s, vt = np.linalg.svd(K)
    rank = int(np.sum(s > 1e-12 * max(s[0], 1.0)))
    null = vt[rank:].T                                        # (n_free, n_free - rank)
    grad_p = np.full(3, 1.0 / 3.0) @ Pm
    grad_q = _grad_q(sigma) @ Pm
    trace = np.ones(3) @ Pm
    zero = np.zeros(Pm.shape[1])
    L = np.array([np.r_[grad_p / scale, zero], np.r_[grad_q / scale, zero], np.r_[zero, -float(v) * trace]])
    image = L @ null
    u, sv, _ = np.linalg.svd(image)
    normal = u[:, -1]
    if normal[2] < 0 or (normal[2] == 0 and normal[np.argmax(np.abs(normal))] < 0):
        normal = -normal
    return normal, np.pad(sv, (0, 3 - len(sv)))


def angle_between_planes(n1, n2):
    """Angle in degrees between two planes given by their unit normals."""
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(n1, n2)), 0.0, 1.0))))


def scaled(columns, scale):
    """The points ``(p/scale, q/scale, v)`` of trajectory columns."""
    return np.stack([columns["p"] / scale, columns["q"] / scale, columns["v"]], axis=1)


def arrival_direction(columns, target, scale, near=1e-2, nearer=REACHED):
    """Unit direction of motion of a trajectory as it reaches ``target`` = ``(p, q, v)``.

    The chord between the first saved points closer to the target than ``near`` and than
    ``nearer`` (scaled distances), oriented along the motion. Raises ``ValueError`` if the
    trajectory never comes within ``nearer``.
    """
    X = scaled(columns, scale)
    T = np.array([target[0] / scale, target[1] / scale, target[2]])
    dist = np.linalg.norm(X - T, axis=1)
    if not np.any(dist < nearer):
        raise ValueError(f"the trajectory ends {dist.min():.3g} from the critical state, not within {nearer:g}")
    i = int(np.argmax(dist < near))
    j = int(np.argmax(dist < nearer))
    if j <= i:
        i = max(j - 1, 0)
    d = X[j] - X[i]
    return d / np.linalg.norm(d)


def drained_arrival_rowe(params, s3):
    """Closed form of the drained arrival at the critical state ``s1/s3 = 1 + M, psi = 0``.

    Isotropic law, Rowe's ``nu = r/(2(1+M))`` with ``r = s1/s3``, and
    :class:`~granjax.DensityStiffness` on its dense branch. At constant ``s3`` and with
    ``eps1`` as time, ``dr = E/s3``, ``deps_v = (1 - 2 nu) deps1`` and
    ``dpsi = -v deps_v + lam dp/p``; linearised in ``x = r - (1 + M)`` and ``psi`` (``1 - 2nu =
    -x/(1+M)``, ``E = E_s (-M k_p psi - x)/M``) this is a 2x2 linear flow, and trajectories
    arrive along its slow eigenvector. Returns the unit direction in
    ``(p/p_cs, q/p_cs, v)`` (pointing into the critical state from the dense side, where
    ``q`` falls) and the slope ``S = p_cs dv/dp`` of the arrival.
    """
    M, lam, k_p = float(params["M"]), float(params["lam"]), float(params["k_p"])
    rc = 1.0 + M
    p_cs, _, v_cs = _cs_point(params, s3)
    E_s = float(params["E_ref"]) * (s3 / float(params["p_ref"])) ** float(params["n"])
    a = E_s / (M * s3)
    b = lam * E_s / (3.0 * p_cs * M)
    c = M * k_p
    J = np.array([[-a, -a * c], [v_cs / rc - b, -b * c]])    # d(x, psi)/d eps1 = J (x, psi)
    w, vec = np.linalg.eig(J)
    if np.any(np.real(w) >= 0):
        raise ValueError(f"the drained flow is not attracted to the critical state (eigenvalues {w})")
    slow = np.real(vec[:, int(np.argmax(np.real(w)))])
    dx, dpsi = slow
    dp = s3 * dx / 3.0
    dq = s3 * dx
    dv = dpsi - lam * dp / p_cs
    d = np.array([dp / p_cs, dq / p_cs, dv])
    d = d / np.linalg.norm(d)
    if d[1] > 0:                                               # arriving from the peak side: q falls
        d = -d
    return d, float(dv / dp * p_cs)


def _cs_point(params, s3):
    """The critical state a drained test at ``s3`` ends at (Rowe: ``s1/s3 = 1 + M``)."""
    M = float(params["M"])
    p_cs = s3 * (3.0 + M) / 3.0
    return np.array([p_cs, M * s3, float(critical_specific_volume(params, p_cs))])


def _plane_limit(law, params, c, target, scale, floor=2e-4):
    """:func:`incremental_plane` at the saved point nearest the target but at least
    ``floor`` from it (closer, ``(1 - 2 nu)/E`` is a ratio of round-off)."""
    X = scaled(c, scale)
    dist = np.linalg.norm(X - np.array([target[0] / scale, target[1] / scale, target[2]]), axis=1)
    ok = np.flatnonzero(dist >= floor)
    k = int(ok[np.argmin(dist[ok])])
    sigma = [c["sig1"][k], c["sig2"][k], c["sig3"][k]]
    return incremental_plane(law, params, sigma, c["v"][k], scale=scale)[0], float(dist[k])


def hvorslev_roscoe(law, params, s3=150.0, dense=(0.70, 0.80), loose=(0.90,), p_undrained_dense=60.0,
                    p_undrained_loose=400.0, b_values=(0.0, 0.25, 0.5)):
    """Trajectories of one critical state, and the planes they arrive in.

    The critical state is the end of a drained test at ``s3`` (``p_cs = s3 (3 + M)/3``,
    ``v_cs`` on the critical state line). Paths: drained at ``s3`` from dense and loose
    ``e0``; undrained at ``v = v_cs`` from ``p_undrained_dense < p_cs`` and from
    ``p_undrained_loose > p_cs``; constant ``p = p_cs`` at ``v = v_cs``. For each: where it
    ends, its arrival direction and the limit of the incremental plane along it; then the
    closed-form drained arrival, whether the arrival directions are coplanar (the
    determinant of three unit directions; 0 if one plane holds them), the plane of the
    singular zone at the critical state itself, and the planes of three independent
    increments at one ``(p, q, v)`` for several Lode parameters ``b``.

    Returns ``(summary, curves)``: a JSON-ready dict and the trajectory columns by label.
    """
    from .. import driver as st
    from ..driver import check, initial_state, simulate

    cs = _cs_point(params, s3)
    p_cs, q_cs, v_cs = cs
    scale = p_cs
    runs = [(f"drained e0 = {e0:.2f}", "drained", "dense" if e0 < v_cs - 1 else "loose",
             st.drained_triaxial(1e-3, "eps1 >= 1.5"), initial_state(p=s3, e=e0)) for e0 in (*dense, *loose)]
    runs.append((f"undrained p0 = {p_undrained_dense:g}", "undrained", "dense",
                 st.undrained(1e-3, f"p >= {0.9999 * p_cs}"), initial_state(p=p_undrained_dense, v=v_cs)))
    runs.append((f"undrained p0 = {p_undrained_loose:g}", "undrained", "loose",
                 st.undrained(1e-3, "eps1 >= 0.3"), initial_state(p=p_undrained_loose, v=v_cs)))
    runs.append((f"constant p = {p_cs:g}", "constant_p", "critical",
                 st.constant_p(1e-3, f"q >= {0.9999 * q_cs}"), initial_state(p=p_cs, v=v_cs)))
    paths, curves, arrivals = [], {}, {}
    for label, kind, side, stage, state0 in runs:
        prog = st.program(stage)
        c = check(simulate(law, params, prog, state0), prog).columns()
        curves[label] = c
        end = np.array([c["p"][-1], c["q"][-1], c["v"][-1]])
        psi_end = float(end[2] - critical_specific_volume(params, end[0]))
        dist = float(np.linalg.norm((end - cs) / np.array([scale, scale, 1.0])))
        row = dict(label=label, kind=kind, side=side, p0=float(np.mean(state0.sigma)), e0=float(state0.v) - 1.0,
                   p_end=float(end[0]), q_end=float(end[1]),
                   eta_end=float(end[1] / end[0]), psi_end=psi_end, distance=dist, reaches=dist < REACHED)
        if row["reaches"]:
            d = arrival_direction(c, cs, scale)
            n, at = _plane_limit(law, params, c, cs, scale)
            row.update(arrival=d.tolist(), plane_limit=n.tolist(), plane_at_distance=at)
            arrivals.setdefault(kind, d)
        paths.append(row)
    d_closed, slope = drained_arrival_rowe(params, s3)
    kinds = ("drained", "undrained", "constant_p")
    triple = (float(np.linalg.det(np.stack([arrivals[k] for k in kinds]))) if all(k in arrivals for k in kinds)
              else None)
    closed = np.stack([d_closed, np.array([1.0, q_cs / p_cs, 0.0]) / np.hypot(1.0, q_cs / p_cs), [0.0, 1.0, 0.0]])
    at_cs, sv_cs = incremental_plane(law, params, [s3 * (1 + float(params["M"])), s3, s3], v_cs, scale=scale)
    # three independent increments at one (p, q, v): sigma from p, q and b = (s2 - s3)/(s1 - s3)
    true_tx = []
    q0 = 0.9 * q_cs
    for b in b_values:
        span = q0 / np.sqrt(1.0 - b + b * b)                       # s1 - s3
        s3b = p_cs - span * (1.0 + b) / 3.0
        sig = np.array([s3b + span, s3b + b * span, s3b])
        n, sv = incremental_plane(law, params, sig, v_cs, scale=scale, axisymmetric=False)
        true_tx.append(dict(b=b, sigma=sig.tolist(), normal=n.tolist(), singular_values=sv.tolist()))
    n0 = np.array(true_tx[0]["normal"])
    rc = law.characteristic_ratio(params)
    for t in true_tx:
        n = np.array(t["normal"])
        t["angle_to_b0_deg"] = angle_between_planes(n0, n)
        t["slope_pcs_dv_dp"] = float(-n[0] / n[2])
        # the characteristic (critical) stress ratio q/p of this b, where s1/s3 = 1 + M
        sig = np.array([float(rc), 1.0 + t["b"] * (float(rc) - 1.0), 1.0])
        t["eta_critical"] = float(np.sqrt(1.5 * np.sum((sig - sig.mean()) ** 2)) / sig.mean())
    summary = dict(
        critical_state=dict(p=float(p_cs), q=float(q_cs), v=float(v_cs), s3=float(s3)),
        scale="(p/p_cs, q/p_cs, v)",
        paths=paths,
        drained_arrival_closed_form=dict(direction=d_closed.tolist(), slope_pcs_dv_dp=slope),
        arrival_triple_product=triple,
        arrival_triple_product_closed_form=float(np.linalg.det(closed)),
        plane_at_critical_state=dict(normal=at_cs.tolist(), singular_values=sv_cs.tolist()),
        true_triaxial_state=dict(p=float(p_cs), q=float(q0), v=float(v_cs)),
        true_triaxial=true_tx,
    )
    return summary, curves


def drained_end(law, params, s3=150.0, e0=0.90, eps1=1.0):
    """Where a drained test at ``s3`` from ``e0`` is at ``eps1``: ``psi``, ``eta`` there."""
    from .. import driver as st
    from ..driver import check, initial_state, simulate

    prog = st.program(st.drained_triaxial(1e-3, f"eps1 >= {eps1}"))
    c = check(simulate(law, params, prog, initial_state(p=s3, e=e0)), prog).columns()
    return dict(psi=float(c["v"][-1] - critical_specific_volume(params, c["p"][-1])), eta=float(c["eta"][-1]),
                s3=s3, e0=e0, eps1=eps1)
