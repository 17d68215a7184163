"""Exact gradients of the linear engine's gains: implicit differentiation plus an adjoint.

The linear gains (granwork.linear.packing.linear_gain_maps) are G_c = |z_c| / denom_c with z_c the x
amplitude of the output in case c, from

    A(omega) u_f = -K_fp u_p,    A = K_ff - omega^2 M + i omega B,

K = K(q*(k), k) the Hessian at the relaxed packing q*(k), which solves grad_q E(q*, k) = 0.
For a parameter p, with lam = A^-1 e_out (A is complex symmetric, so this one solve is the adjoint
for all four cases, and it shares the forward factorisation):

    dz_c/dp = -lam^T (dK/dp) u_c            (lam and u over all DOFs, lam = 0 on the ports)
    dK/dk_m = dK/dk_m|_q + sum_l dK/dq_l dq_l/dk_m,   dq/dk_m = -K^-1 d(grad E)/dk_m.

The position term is contracted first: T_l = -lam^T (dK/dq_l) u_c (third derivatives of each
contact's energy, derived per contact below), mu = K^-1 T, and its share of dz_c/dk_m is
-mu^T d(grad E)/dk_m. So a full Jacobian costs one extra right-hand side per frequency on the
forward factorisation, one real factorisation of K and four real-pair solves per frequency, and
O(contacts) contractions, whatever the number of disks.

Both contact laws have an energy linear in the contact stiffness (harmonic 1/2 k s^2, WCA with
eps = k times a constant), so d/dk_ij of a contact's gradient or Hessian is that term divided by k_ij.

K has the zero mode of the periodic box (rigid x translation; the walls hold y). The gains,
lam^T dK u and d(grad E)/dk are all blind to it, so dq/dk is computed in the gauge dq_x0 = 0
(the x DOF of particle 0 pinned): that row of K dq = b is implied by the others because both
sides sum to zero over the x DOFs.

``mixing = "published"``: k_ij = k_i when k_i == k_j, else k_i k_j/(k_i+k_j). On the set
k_i == k_j the function is continuous only along directions that keep the pair equal; across it
(any step that separates the two) k_ij jumps from k to about k/2 and no derivative exists. The
gradient returned for an equal pair is dk_ij/dk_i = dk_ij/dk_j = 1/2: exact along every
direction that keeps the pair equal (their sum is the slope 1 of k_ij = k_i on the diagonal),
and the minimum-norm such choice, i.e. it puts nothing on the direction (1, -1) where the gains
jump. It is also the gradient of 2 k_i k_j/(k_i+k_j), the smooth law that equals the published
one on the whole diagonal. An optimiser that separates equal disks therefore sees a jump the
gradient did not predict; off the diagonal the published law is the series law and the gradient
is exact.

DOF order as in granwork.linear.packing: ``x0, y0, x1, y1, ...``.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from granwork.linear import packing as linear
from granwork.linear.packing import CASES
from granwork.system.contact import law as contact_law


def pair_stiffness_partials(ki: np.ndarray, kj: np.ndarray, mixing: str = "published"):
    """(dk_ij/dk_i, dk_ij/dk_j), each shaped like ``ki``; see the module docstring for equal pairs."""
    ki = np.asarray(ki, float)
    kj = np.asarray(kj, float)
    s2 = (ki + kj) ** 2
    di, dj = kj * kj / s2, ki * ki / s2
    if mixing == "published":
        eq = ki == kj
        di = np.where(eq, 0.5, di)
        dj = np.where(eq, 0.5, dj)
    elif mixing != "series":
        raise ValueError(f"mixing must be one of {linear.MIXINGS}, got {mixing!r}")
    return di, dj


def radial_third(r: np.ndarray, cut: float, k: np.ndarray, contact: str, diameter: float | None = None) -> np.ndarray:
    """d3E/dr3 of a contact at separation ``r`` (< ``cut``), stiffness ``k`` (laws of linear._radial)."""
    if contact == "harmonic":
        return np.zeros(np.shape(r))
    eps = linear._wca_eps(np.asarray(k, float), contact, cut if diameter is None else diameter)
    sr6 = (cut * linear._WCA_SIGMA_FACTOR / r) ** 6
    # d/dr of 4 eps (156 sr12 - 42 sr6)/r^2, with d(sr^m/r^2)/dr = -(m+2) sr^m/r^3
    return 4.0 * eps * (-2184.0 * sr6 * sr6 + 336.0 * sr6) / r ** 3


def _gather(idx: np.ndarray, n: int):
    """Sparse ``[n, len(idx)]`` 0/1 matrix: ``_gather(idx, n) @ v`` sums the rows of ``v`` by ``idx``."""
    m = len(idx)
    return scipy.sparse.csr_matrix((np.ones(m), (idx, np.arange(m))), shape=(n, m))


def _solve(a, rhs):
    """``a^-1 rhs``: one factorisation per call (sparse: SuperLU; dense: LAPACK gesv, which on
    small systems is faster than a kept LU whose getrs threads badly on a shared machine)."""
    if scipy.sparse.issparse(a):
        return scipy.sparse.linalg.splu(a.tocsc(), permc_spec=linear._ORDERING).solve(rhs)
    return np.linalg.solve(a, rhs)


def gains_and_jacobian(pos, k, diameter, lx, ly, source, input1, input2, output, omegas,
                       amplitude=1e-3, phase=0.0, damping=1.0, mass=1.0, mixing="published",
                       contact="harmonic", wrt_omega=False, wrt_phase=False):
    """Gains ``[n_omega, 4]`` at ``output`` and their Jacobian ``[n_omega, 4, n_params]``.

    Same arguments and gains as ``granwork.linear.packing.linear_gains`` (``pos`` ``[n, 2]`` relaxed for
    ``k`` ``[n]``; ``omegas`` ``[n_omega]``). Parameters, in order: the ``n`` disk stiffnesses,
    then (``wrt_omega``) the drive frequency (row w: dG[w]/d omega at omegas[w]), then
    (``wrt_phase``) the phase of input 2. The relaxed packing moves with k: its derivative is
    included (module docstring).
    """
    pos = np.asarray(pos, float)
    k = np.asarray(k, float)
    omegas = np.atleast_1d(np.asarray(omegas, float))
    linear._check(mixing, contact)
    n = len(pos)
    n2 = 2 * n
    ports, free = linear._port_dofs([source, input1, input2], n2)
    if 2 * output not in set(free.tolist()):
        raise ValueError(f"output {output} must not be a driven port")
    out_f = int(np.searchsorted(free, 2 * output))

    i, j, dx, dy, r = linear.contacts(pos, diameter, lx, ly)
    kij = linear.pair_stiffness(k[i], k[j], mixing)
    dki, dkj = pair_stiffness_partials(k[i], k[j], mixing)
    _, de, d2e = linear._radial(r, diameter, kij, contact, diameter)
    d3e = radial_third(r, diameter, kij, contact, diameter)
    nv = np.stack([dx / r, dy / r], axis=1)[:, :, None]  # [m, 2, 1]: broadcasts over cases
    a_coef = (d2e - de / r)[:, None]  # K = a n n^T + (E'/r) 1
    c_coef = (d3e - 3.0 * d2e / r + 3.0 * de / (r * r))[:, None]
    tang = (de / r)[:, None]
    w, dw, sign = linear._wall_contacts(pos, diameter, ly)
    _, dew, d2w = linear._radial(dw, diameter / 2, k[w], contact, diameter)
    d3w = radial_third(dw, diameter / 2, k[w], contact, diameter)

    gi, gj, gw = _gather(i, n), _gather(j, n), _gather(w, n)
    gij = gi - gj
    H = linear._hessian_auto(pos, k, diameter, lx, ly, mixing, contact)
    sparse = scipy.sparse.issparse(H)
    if sparse:
        H = H.tocsr()
        hfree = H[free]
        hff, hfp = hfree[:, free], hfree[:, 2 * ports].toarray()
        keep = np.arange(1, n2)
        kpin = H[keep][:, keep]
    else:
        hff, hfp = H[np.ix_(free, free)], H[np.ix_(free, 2 * ports)]
        kpin = H[1:, 1:]
    mvec = linear._dof_vector(mass, n)[free]
    bvec = linear._dof_vector(damping, n)[free]

    up = linear._case_amplitudes(amplitude, phase)  # [3, 4]
    denom = amplitude * (1.0 + np.array([b1 + b2 for b1, b2 in CASES], float))
    rhs = np.zeros((len(free), 5), complex)
    rhs[:, :4] = -(hfp @ up)
    rhs[out_f, 4] = 1.0  # the adjoint's source: A is symmetric, so lam = A^-1 e_out

    n_par = n + int(wrt_omega) + int(wrt_phase)
    n_w = len(omegas)
    dz = np.zeros((n_w, 4, n_par), complex)
    z = np.empty((n_w, 4), complex)
    t_all = np.empty((n_w, n2, 4), complex)
    fields = []
    for row, omega in enumerate(omegas):
        diag = -omega * omega * mvec + 1j * omega * bvec
        a = (hff + scipy.sparse.diags(diag)).astype(complex) if sparse else hff + np.diag(diag)
        sol = _solve(a, rhs)
        u = np.zeros((n2, 4), complex)
        u[free] = sol[:, :4]
        u[2 * ports] = up
        lam = np.zeros(n2, complex)
        lam[free] = sol[:, 4]
        z[row] = u[2 * output]
        # pair contacts: du [m, 2, cases], dl [m, 2, 1]; the bilinear form is dl^T K(d) du, d = p_j - p_i
        U = u.reshape(n, 2, 4)
        du = U[j] - U[i]
        dl = (lam.reshape(n, 2)[j] - lam.reshape(n, 2)[i])[:, :, None]
        ln = (dl * nv).sum(1)  # [m, 1]
        un = (du * nv).sum(1)  # [m, 4]
        lu = (dl * du).sum(1)  # [m, 4]
        direct = a_coef * ln * un + tang * lu  # lam^T K_c u
        # S = d/dd (dl^T K(d) du): dK_ab/dd_c = (a/r)(d_ab n_c + d_ac n_b + d_bc n_a) + C n_a n_b n_c
        s = (a_coef / r[:, None])[:, None, :] * (lu[:, None, :] * nv + ln[:, None, :] * du + un[:, None, :] * dl) \
            + (c_coef * ln * un)[:, None, :] * nv  # [m, 2, 4]
        t = (gij @ s.reshape(len(i), 8)).reshape(n, 2, 4)  # T = -d(lam^T K u)/dq
        # walls: lam^T K_w u = lam_y E2 u_y, and d/dy of E2(d) is sign E3 (2nd, 3rd derivatives in d)
        lwy, uwy = lam[2 * w + 1][:, None], u[2 * w + 1]
        direct_w = d2w[:, None] * lwy * uwy
        t[:, 1] += gw @ (-(sign * d3w)[:, None] * lwy * uwy)
        t_all[row] = t.reshape(n2, 4)
        fields.append((direct, direct_w))
        col = n
        if wrt_omega:
            dadw = -2.0 * omega * mvec + 1j * bvec
            dz[row, :, col] = -(lam[free] * dadw) @ u[free]
            col += 1
        if wrt_phase:
            # u_p of input 2 is a b e^{i phase}: d rhs = -K_f,in2 i u_in2
            dz[row, :, col] = -1j * up[2] * (lam[free] @ hfp[:, 2])

    # one real solve of K (gauge dq_x0 = 0) for every frequency and case: mu = K^-1 T
    t_flat = t_all[:, 1:].transpose(1, 0, 2).reshape(n2 - 1, 4 * n_w)
    sol_mu = _solve(kpin, np.concatenate([t_flat.real, t_flat.imag], axis=1))
    mu_all = np.zeros((n2, 4 * n_w), complex)
    mu_all[1:] = sol_mu[:, :4 * n_w] + 1j * sol_mu[:, 4 * n_w:]
    mu_all = mu_all.reshape(n, 2, n_w, 4)
    for row in range(n_w):
        direct, direct_w = fields[row]
        mu = mu_all[:, :, row]
        # d(grad E)/dk_ij = grad E_c / k_ij; mu^T grad E_c = E' (dmu . n)
        relax_c = de[:, None] * ((mu[j] - mu[i]) * nv).sum(1)
        per_c = -(direct + relax_c) / kij[:, None]  # dz/dk_ij [m, 4]
        relax_w = (dew * sign)[:, None] * mu[w, 1]
        per_w = -(direct_w + relax_w) / k[w][:, None]
        dz[row, :, :n] = (gi @ (dki[:, None] * per_c) + gj @ (dkj[:, None] * per_c) + gw @ per_w).T
    gains = np.abs(z) / denom
    jac = (np.conj(z)[:, :, None] * dz).real / (np.abs(z) * denom)[:, :, None]
    return gains, jac


def material_gains_and_jacobian(m, model, omegas, engine=None, wrt_omega=False, wrt_phase=False):
    """:func:`gains_and_jacobian` for a ``Material`` under a ``Model``, the packing relaxed (and
    cached) by ``engine`` (a ``LinearEngine``; a new one when None). Gains ``[n_omega, 4]``
    equal the linear engine's (``granwork.evaluation.engine_gains``); Jacobian ``[n_omega, 4, n (+1 omega) (+1 phase)]``."""
    from granwork.linear.engine import LinearEngine
    engine = engine or LinearEngine()
    pos = engine.relax(m, model).relaxed
    lat = m.lattice
    phase = m.phase if m.phase is not None else model.phase
    return gains_and_jacobian(pos, m.k, lat.diameter, lat.lx, lat.ly, m.source_index, m.input1, m.input2,
                              m.output_index, np.asarray(omegas, float), model.amplitude, phase,
                              model.damping, model.mass, model.mixing, contact_law(model), wrt_omega, wrt_phase)
