"""The return mapping's adjoint, written by hand: what ``DiffMPM`` runs instead of Taichi's autodiff
of its material kernel.

Taichi differentiates the material update (``solver.material_series`` + ``kirchhoff``) statement by
statement, through the Newton iterations of the polar decomposition, and its optimiser cannot
compile that adjoint in reasonable time (``differentiable._cfg_optimisation``): it was 3.0 ms of a
quick substep's 8 ms backward. Here each stage has its closed-form vector-Jacobian product:

* Kirchhoff stress tau = 2 mu (Fe - R) Fe^T + lam J (J - 1) I: linear in its parts, with
  dJ = <cof Fe, dFe>.
* The series return mapping Fe = R exp(P(log S)), S = R^T F the symmetric stretch: a matrix power
  series p(X) = sum c_k X^k has the adjoint sum_k c_k sum_{i+j=k-1} X^i G X^j (X symmetric); the
  projection P onto the yield surface keeps the trace and scales the deviator to the yield strain.
* The polar decomposition F = R S (the implicit derivative of the exact factors, not of the three
  Newton steps, which converge to 1e-10 on the series path's stretches): with Omega = R^T dR skew,
  R^T dF = Omega S + dS, so (tr S I - S) omega = axial(R^T dF - dF^T R) and
  F_bar = R (S_bar + [y]x), y = (tr S I - S)^-1 (axial(A - A^T) - axial(S_bar S - S S_bar)), A = R^T R_bar.

The svd path (large stretches) is a stop-gradient, as before. ``tests/test_mpm_diff.py`` checks the
whole against central differences of the forward functions, particle by particle, and the horizon's
gradient against central differences of the loss.
"""

import taichi as ti

from dgform.sim.mpm.solver import _SERIES_LIMIT, exp_series, polar_newton, series_return_map

@ti.func
def _skew(y):
    """[y]x: the cross-product matrix of a 3-vector."""
    z = 0.0 * y[0]
    return ti.Matrix([[z, -y[2], y[1]], [y[2], z, -y[0]], [-y[1], y[0], z]])


@ti.func
def _cofactor(A):
    """cof A = det(A) A^-T, without the division (defined for a singular A too)."""
    return ti.Matrix([[A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1], A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2],
                       A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]],
                      [A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2], A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0],
                       A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]],
                      [A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1], A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2],
                       A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]]])


@ti.func
def _axial_of_difference(A):
    """axial(A - A^T) = (A32 - A23, A13 - A31, A21 - A12)."""
    return ti.Vector([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


@ti.func
def series_vjp(X, G, c1, c2, c3, c4):
    """Adjoint of p(X) = c1 X + c2 X^2 + c3 X^3 + c4 X^4 (X symmetric) for the output's adjoint G."""
    X2 = X @ X
    X3 = X2 @ X
    GX = G @ X
    XG = X @ G
    return (c1 * G + c2 * (GX + XG) + c3 * (GX @ X + X @ GX + X @ XG)
            + c4 * (GX @ X2 + X @ GX @ X + X2 @ GX + X3 @ G))


@ti.func
def polar_vjp(R, S, R_bar, S_bar, I):
    """F_bar of F = R S (R a rotation, S symmetric positive definite) for the adjoints of R and S."""
    Sb = 0.5 * (S_bar + S_bar.transpose())
    c = _axial_of_difference(R.transpose() @ R_bar) - _axial_of_difference(Sb @ S)
    G = S.trace() * I - S
    y = G.inverse() @ c
    return R @ (Sb + _skew(y))


@ti.func
def kirchhoff_vjp(Fe, R, tau_bar, phys: ti.template()):
    """(Fe_bar, R_bar) of ``solver.kirchhoff`` for the stress's adjoint tau_bar."""
    J = Fe.determinant()
    cof = _cofactor(Fe)
    Fe_bar = 2.0 * phys.mu * (tau_bar @ Fe + tau_bar.transpose() @ (Fe - R)) \
        + (phys.lam * (2.0 * J - 1.0) * tau_bar.trace()) * cof
    return Fe_bar, -2.0 * phys.mu * tau_bar @ Fe


@ti.func
def material_vjp(Ft, svd_path, Fe_bar, tau_bar, phys: ti.template()):
    """Adjoint of the return mapping and stress of a trial F (``_material_k``'s per-particle work):
    Ft_bar for the adjoints of the elastic F and of the Kirchhoff stress. ``svd_path``: the particle
    took the svd path (where the series does not hold), whose results are constants."""
    I = ti.Matrix.identity(phys.real, 3)
    Ft_bar = ti.Matrix.zero(phys.real, 3, 3)
    R = I
    S = I
    polar = Ft.determinant() > 0.5
    if polar:
        R = polar_newton(Ft)
        S = R.transpose() @ Ft
        S = 0.5 * (S + S.transpose())
    X = S - I
    fast = polar and X.norm_sqr() < _SERIES_LIMIT * _SERIES_LIMIT
    if fast or not svd_path:  # (the svd path's constants pass no gradient to Ft)
        # the forward of the series path (as solver.material_series), keeping what the adjoint reads
        D = ti.Matrix.zero(phys.real, 3, 3)
        Lp = ti.Matrix.zero(phys.real, 3, 3)
        Sp = I
        dn = ti.cast(0.0, phys.real)
        plastic = False
        Fe = Ft
        if fast:
            D, dn, Lp, plastic = series_return_map(X, phys)
            if plastic:
                Sp = exp_series(Lp, phys)
                Fe = R @ Sp
        Fe_b, R_bar = kirchhoff_vjp(Fe, R, tau_bar, phys)
        Fe_b += Fe_bar
        S_bar = ti.Matrix.zero(phys.real, 3, 3)
        if plastic:
            R_bar += Fe_b @ Sp.transpose()
            Lp_bar = series_vjp(Lp, R.transpose() @ Fe_b, 1.0, 0.5, 1.0 / 6.0, 1.0 / 24.0)
            ys = phys.yield_strain
            D_bar = (ys / dn) * Lp_bar - (ys / (dn * dn * dn)) * (Lp_bar * D).sum() * D
            L_bar = D_bar + ((Lp_bar.trace() - D_bar.trace()) / 3.0) * I
            S_bar = series_vjp(X, L_bar, 1.0, -0.5, 1.0 / 3.0, -0.25)
        else:
            Ft_bar += Fe_b  # Fe = Ft
        if polar:
            Ft_bar += polar_vjp(R, S, R_bar, S_bar, I)
    return Ft_bar
