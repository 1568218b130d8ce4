"""Bi-RP relative motion model: a time-indexed GMM over the left handle seen from the right hand.

Bi-RP (Liu et al. 2023) treats the other arm's trajectory as a dynamic task frame: the relative
motion zeta_c = R_r^T (x_l - x_r) (A_c,t = R_r, b_c,t = 0) is learned from the demonstrations as a
GMM over (phase, zeta_c), and Gaussian mixture regression (GMR) gives the phase-conditioned mean and
covariance that the planner turns into a coupling cost. EM is sklearn's GaussianMixture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.core.errors import InputError
from dgform.core.geometry import quat_to_matrix


@dataclass(frozen=True)
class RelativeConfig:
    components: int = 4          # K = 4 Gaussians (REFERENCE: typical Bi-RP setting)
    samples_per_demo: int = 200  # each demo resampled to this many phases before EM
    reg_covar: float = 1e-8      # EM regulariser (m^2); keeps components well-posed
    min_std_m: float = 2e-4      # floor on GMR's relative std, so no demo set gives infinite precision
    seed: int = 0


@dataclass(frozen=True)
class RelativeModel:
    """GMM over [phase, zeta_c (3)]: weights [K], means [K, 4], covariances [K, 4, 4]."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    min_std_m: float

    def predict(self, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GMR at phases [T] in [0, 1] -> mean [T, 3] and covariance [T, 3, 3] of zeta_c."""
        s = np.asarray(phase, dtype=float)[:, None]                           # [T, 1]
        mu_s, mu_z = self.means[:, 0], self.means[:, 1:]                      # [K], [K, 3]
        var_s = self.covariances[:, 0, 0]                                     # [K]
        cov_zs = self.covariances[:, 1:, 0]                                   # [K, 3]
        cov_zz = self.covariances[:, 1:, 1:]                                  # [K, 3, 3]
        log_h = np.log(self.weights) - 0.5 * (np.log(2 * np.pi * var_s) + (s - mu_s) ** 2 / var_s)
        h = np.exp(log_h - log_h.max(axis=1, keepdims=True))
        h /= h.sum(axis=1, keepdims=True)                                     # [T, K]
        gain = cov_zs / var_s[:, None]                                        # [K, 3]
        m_k = mu_z[None] + (s - mu_s)[:, :, None] * gain[None]               # [T, K, 3]
        c_k = cov_zz - gain[:, :, None] * cov_zs[:, None, :]                  # [K, 3, 3]
        mean = np.einsum("tk,tki->ti", h, m_k)
        second = np.einsum("tk,kij->tij", h, c_k) + np.einsum("tk,tki,tkj->tij", h, m_k, m_k)
        cov = second - mean[:, :, None] * mean[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2)) + self.min_std_m**2 * np.eye(3)
        return mean, cov


def relative_motion(poses: np.ndarray) -> np.ndarray:
    """Handle poses [T, 2, 7] (left, right) -> zeta_c [T, 3]: x_l - x_r in the right hand's frame."""
    R_r = quat_to_matrix(poses[:, 1, 3:7])
    return np.einsum("tji,tj->ti", R_r, poses[:, 0, :3] - poses[:, 1, :3])


def fit_relative_model(demo_handle_trajectories: list[np.ndarray],
                       cfg: RelativeConfig = RelativeConfig()) -> RelativeModel:
    """EM on the demonstrations' relative motion against normalised phase (demos may differ in length).

    Bad demonstrations raise ``InputError`` naming the demonstration (its index in the list)."""
    from sklearn.mixture import GaussianMixture

    if not len(demo_handle_trajectories):
        raise InputError("demonstrations", "", "no demonstration to fit the relative motion to; expected at least one")
    rows = []
    for i, demo in enumerate(demo_handle_trajectories):
        try:
            demo = np.asarray(demo, dtype=float)
        except (TypeError, ValueError):
            raise InputError("demonstrations", f"demonstration {i}", "expected an array of handle poses") from None
        if demo.ndim != 3 or demo.shape[1:] != (2, 7) or len(demo) < 2:
            raise InputError("demonstrations", f"demonstration {i}",
                             f"handle poses must be [T, 2, 7] with T >= 2, got {list(demo.shape)}")
        if not np.all(np.isfinite(demo)):
            raise InputError("demonstrations", f"demonstration {i}", "handle poses contain NaN or inf")
        zeta = relative_motion(demo)
        phase = np.linspace(0.0, 1.0, len(demo))
        query = np.linspace(0.0, 1.0, cfg.samples_per_demo)
        resampled = np.stack([np.interp(query, phase, zeta[:, i]) for i in range(3)], axis=1)
        rows.append(np.column_stack([query, resampled]))
    data = np.concatenate(rows)
    gmm = GaussianMixture(cfg.components, covariance_type="full", reg_covar=cfg.reg_covar,
                          random_state=cfg.seed, init_params="kmeans", n_init=1)
    gmm.fit(data)
    return RelativeModel(gmm.weights_, gmm.means_, gmm.covariances_, cfg.min_std_m)


def rigid_pin_model(pin_length: float, std_m: float) -> RelativeModel:
    """Without demonstrations: the left handle sits at -pin_length on the right hand's x axis."""
    mean = np.array([[0.5, -pin_length, 0.0, 0.0]])
    cov = np.diag([1.0, std_m**2, std_m**2, std_m**2])[None]
    return RelativeModel(np.ones(1), mean, cov, 0.0)
