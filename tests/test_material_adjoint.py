"""The return mapping's hand-written adjoint (``dgform.sim.mpm.material_adjoint``) is the derivative
of the forward functions the solvers run: central differences of <Fe_bar, Fe(F)> + <tau_bar, tau(F)>
agree with it particle by particle, elastic and plastic, in float64; the svd path passes nothing. (Kernels here: no annotations import.)"""

import numpy as np
import pytest

from dgform.sim.config import SimConfig

M = 256


@pytest.fixture(scope="module")
def kernels(taichi_cpu):
    import taichi as ti

    from dgform.sim.mpm.material_adjoint import material_vjp
    from dgform.sim.mpm.solver import kirchhoff, material_series, set_physics_constants

    class Physics:
        real, ad = ti.f64, True

    phys = Physics()
    set_physics_constants(phys, SimConfig.preset("quick"))
    mats = ti.types.ndarray(dtype=ti.types.matrix(3, 3, ti.f64), ndim=1)

    @ti.kernel
    def forward(F: mats, Fe: mats, tau: mats, series: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        for i in range(F.shape[0]):
            fast, e, R = material_series(F[i], phys)
            Fe[i], tau[i], series[i] = e, kirchhoff(e, R, phys), 1 if fast else 0

    @ti.kernel
    def vjp(F: mats, Fe_bar: mats, tau_bar: mats, svd: ti.i32, out: mats):
        for i in range(F.shape[0]):
            out[i] = material_vjp(F[i], svd != 0, Fe_bar[i], tau_bar[i], phys)

    return forward, vjp, phys


def _trial_states(rng, stretch) -> np.ndarray:
    """Rotations times a perturbed identity: trial F around a rotated rest state (``stretch``: the
    perturbation's scale, per particle)."""
    Q, _ = np.linalg.qr(rng.normal(size=(M, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    return Q @ (np.eye(3) + np.reshape(stretch, (-1, 1, 1)) * rng.normal(size=(M, 3, 3)))


def test_adjoint_matches_central_differences(kernels):
    forward, vjp, phys = kernels
    rng = np.random.default_rng(7)
    F = _trial_states(rng, rng.uniform(0.001, 0.02, M))  # inside and beyond the yield strain
    Fe_bar, tau_bar = rng.normal(size=F.shape), rng.normal(size=F.shape) / phys.mu

    def objective(F):
        Fe, tau, series = np.zeros_like(F), np.zeros_like(F), np.zeros(M, np.int32)
        forward(F, Fe, tau, series)
        return (Fe * Fe_bar).sum((1, 2)) + (tau * tau_bar).sum((1, 2)), Fe, series

    _, Fe, series = objective(F)
    plastic = np.abs(Fe - F).max(axis=(1, 2)) > 1e-12
    assert series.all()  # the series path, where the adjoint is exact
    assert 0.2 < plastic.mean() < 0.8  # both branches are checked
    F_bar = np.zeros_like(F)
    vjp(F, Fe_bar, tau_bar, 0, F_bar)
    direction, eps = rng.normal(size=F.shape), 1e-6
    fd = (objective(F + eps * direction)[0] - objective(F - eps * direction)[0]) / (2 * eps)
    ad = (F_bar * direction).sum((1, 2))
    np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


def test_svd_path_is_a_stop_gradient(kernels):
    forward, vjp, phys = kernels
    rng = np.random.default_rng(3)
    F = _trial_states(rng, 0.3)  # stretches beyond the series'
    series = np.zeros(M, np.int32)
    forward(F, np.zeros_like(F), np.zeros_like(F), series)
    F_bar = np.ones_like(F)
    vjp(F, rng.normal(size=F.shape), rng.normal(size=F.shape) / phys.mu, 1, F_bar)
    assert (series == 0).mean() > 0.9
    assert not F_bar[series == 0].any()
