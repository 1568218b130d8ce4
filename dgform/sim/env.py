"""Batched dough-rolling environment: B independent doughs, each with its own rolling pin.

Frames and units: everything the env takes and returns is in the board frame (origin at the board
centre, x right, y away from the robot, z up, board surface z = 0) in metres. Inside, the MPM runs in
sim units in the unit cube: ``p_sim = p_board / m_per_unit + (0.5, 0.5, bound * dx)``.

Actions (one call = one action step = ``cfg.substeps`` MPM substeps of ``cfg.dt``):

* ``step(handle_targets)``: ``[B, 2, 3]`` desired next positions of the left and right handles.
  "Left" is the pin end at -x when yaw is 0. The targets are projected onto the rigid pin (length
  ``2 * half_length_m``): yaw toward the direction left -> right, the centre toward the targets'
  midpoint along the rolling direction and in height (motion along the pin axis is dropped).
* ``step_lowlevel(actions)``: ``[B, 3]`` in [-1, 1]: (roll, yaw, height).

Per-step limits (``PinConfig``, PlasticineLab's action scale): barrel roll ``max_roll`` rad (so the
pin moves at most ``max_roll * radius_m`` = 2 cm per step, rolling without slipping), yaw
``max_yaw`` rad, height ``max_dz_m``. The centre stays within ``|x|, |y| <= workspace_half_m``, its
lowest point on or above the board, and below ``max_height_m``. The motion is spread evenly over the
substeps. Handles do not spin with the barrel: their orientation is the pin's yaw about z.

Faults: an env whose particles become non-finite or leave the grid stops advancing, is reset with
its next scene seed, and ``nan_resets`` counts it; the other envs are untouched.
"""

from __future__ import annotations

import weakref
from typing import Callable

import numpy as np

from dgform.core.errors import InputError
from dgform.core.runtime import init_taichi
from dgform.sim.config import SimConfig
from dgform.sim.initial_dough import Scene, SceneSampler
from dgform.sim.pin import LIFT, PinState, start_centre
from dgform.sim.units import to_board, to_sim


class DoughEnv:
    def __init__(self, cfg: SimConfig, n_envs: int = 1, seed: int = 0):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise InputError("DoughEnv", "n_envs", f"must be an int >= 1, got {n_envs!r}")
        init_taichi(cfg.arch)
        import taichi as ti

        from dgform.sim.mpm.solver import acquire_solver, release_solver

        if cfg.arch == "cuda" and ti.lang.impl.current_cfg().arch != ti.cuda:
            raise InputError("SimConfig", "arch", "cuda was asked for but Taichi fell back to the CPU "
                             "(no CUDA driver or GPU found); use --arch cpu")

        self.cfg = cfg
        self.n_envs = int(n_envs)
        self.solver = acquire_solver(cfg, self.n_envs)
        weakref.finalize(self, release_solver, self.solver)
        self.sampler = SceneSampler(cfg.scene)
        self.pin = PinState(cfg.pin, self.n_envs)
        self.pin_radius = cfg.pin.radius_m
        self.pin_half_length = cfg.pin.half_length_m
        self.nan_resets = 0
        self.substeps_done = 0
        self.steps_since_reset = np.zeros(self.n_envs, dtype=np.int64)
        self.scenes: list[Scene | None] = [None] * self.n_envs
        self.scene_seeds = np.zeros(self.n_envs, dtype=np.int64)
        self._next_seed = int(seed)
        self._scene_pin_start = np.zeros((self.n_envs, 3))
        self.solver.p_vol.fill(cfg.particle_volume_m3 / cfg.m_per_unit ** 3)
        self.solver.p_mass.fill(self.particle_mass)
        self.reset()

    # ------------------------------------------------------------------ frames
    def to_sim(self, p_board: np.ndarray) -> np.ndarray:
        return to_sim(p_board, self.cfg)

    def to_board(self, p_sim: np.ndarray) -> np.ndarray:
        return to_board(p_sim, self.cfg)

    # ------------------------------------------------------------------ reset
    def _ids(self, env_ids) -> np.ndarray:
        if env_ids is None:
            return np.arange(self.n_envs)
        ids = np.atleast_1d(np.asarray(env_ids, dtype=np.int64))
        if ids.size and (ids.min() < 0 or ids.max() >= self.n_envs):
            raise InputError("DoughEnv.reset", "env_ids", f"must lie in [0, {self.n_envs}), got {ids.tolist()}")
        return ids

    def reset(self, env_ids=None, seeds=None) -> None:
        """Reset envs to fresh scenes; without seeds each env takes the next seed in sequence."""
        ids = self._ids(env_ids)
        if seeds is None:
            seeds = np.arange(self._next_seed, self._next_seed + len(ids))
            self._next_seed += len(ids)
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
        if seeds.shape != ids.shape:
            raise InputError("DoughEnv.reset", "seeds", f"need one seed per env ({len(ids)}), got {len(seeds)}")
        x = self.solver.x.to_numpy()
        for e, s in zip(ids, seeds):
            self.scenes[e], pts = self.sampler.particles(int(s), self.cfg.n_particles)
            self.scene_seeds[e] = s
            x[e] = self.to_sim(pts)
        self._load_positions(ids, x)

    def reset_pin(self, env_ids=None) -> None:
        """Put the pins back in their initial pose over the dough as it is now (the paper does this after
        each short horizon H): centred over its footprint, yaw 0, ``start_depth_m`` into its top.

        Measured against the current dough rather than the one at reset, a flattened dough is not
        rolled from above its new top: every horizon starts in contact, as a person starts a stroke."""
        ids = self._ids(env_ids)
        if self.cfg.pin.reset_over_dough:
            self._place_pins(ids, self.particles()[ids].astype(np.float64))
        else:
            self.pin.set(ids, self._scene_pin_start[ids], np.zeros(len(ids)))
            self.steps_since_reset[ids] = 0

    def _place_pins(self, ids: np.ndarray, pts: np.ndarray) -> np.ndarray:
        centre = start_centre(pts, self.cfg.pin)
        self.pin.set(ids, centre, np.zeros(len(ids)))
        self.steps_since_reset[ids] = 0
        return centre

    def set_state(self, particles: np.ndarray, env_ids=None) -> None:
        """Place particles [len(env_ids), N, 3] (board frame, m) at rest with no deformation; the
        pins restart over the new doughs, as after a reset."""
        ids = self._ids(env_ids)
        p = np.asarray(particles, dtype=np.float64)
        if p.shape != (len(ids), self.cfg.n_particles, 3):
            raise InputError("DoughEnv.set_state", "particles",
                             f"expected shape {(len(ids), self.cfg.n_particles, 3)}, got {p.shape}")
        half = self.cfg.domain_half_m
        if not (np.isfinite(p).all() and np.abs(p[..., :2]).max() < half and p[..., 2].min() >= 0
                and p[..., 2].max() < 1.5 * half):
            raise InputError("DoughEnv.set_state", "particles",
                             f"must be finite, on the board (z >= 0) and within {half:.3f} m of its centre")
        x = self.solver.x.to_numpy()
        x[ids] = self.to_sim(p)
        self._load_positions(ids, x)

    def _load_positions(self, ids: np.ndarray, x: np.ndarray) -> None:
        """Write positions (sim units), zero the dynamics, and start the pins over the new doughs."""
        self.solver.x.from_numpy(x)
        mask = np.zeros(self.n_envs, dtype=np.int32)
        mask[ids] = 1
        self.solver.reset_envs(mask)
        self._scene_pin_start[ids] = self._place_pins(ids, self.to_board(x[ids]).astype(np.float64))

    # ------------------------------------------------------------------ step
    def step(self, handle_targets: np.ndarray, on_substep: Callable[[int, int], None] | None = None) -> np.ndarray:
        """Move each pin toward its handle targets [B, 2, 3]; returns the ids of envs reset for faults.

        ``on_substep(done, n)``, if given, is called after each of the step's ``n`` substeps, while
        ``particles()`` holds the dough as it is then (a viewer shows the states between steps);
        ``handle_poses()`` already reports the step's end. The step's result is the same with or
        without it."""
        t = np.asarray(handle_targets, dtype=np.float64)
        if t.shape != (self.n_envs, 2, 3) or not np.isfinite(t).all():
            raise InputError("DoughEnv.step", "handle_targets",
                             f"expected finite array of shape {(self.n_envs, 2, 3)}, got {t.shape}")
        return self.step_lowlevel(self.pin.lowlevel_from_handles(t), on_substep)

    def lift_pin(self, steps: int) -> None:
        """Lift every env's pin at full speed for ``steps`` steps, rolling and turning nothing: the dough
        is then as it stays once the pin has let go of it (a pressed dough springs back)."""
        lift = np.tile(LIFT, (self.n_envs, 1))
        for _ in range(steps):
            self.step_lowlevel(lift)

    def step_lowlevel(self, actions: np.ndarray, on_substep: Callable[[int, int], None] | None = None) -> np.ndarray:
        """Apply (roll, yaw, height) actions [B, 3], clipped to [-1, 1]; returns faulted env ids.
        ``on_substep`` as in ``step``."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.n_envs, 3) or not np.isfinite(a).all():
            raise InputError("DoughEnv.step_lowlevel", "actions",
                             f"expected finite array of shape {(self.n_envs, 3)}, got {a.shape}")
        start_centre, start_yaw = self.to_sim(self.pin.centre), self.pin.yaw.copy()
        motion = self.pin.apply(a)
        n = self.cfg.substeps
        pin = np.concatenate([
            start_centre, start_yaw[:, None],
            motion.d_centre / self.cfg.m_per_unit / n, motion.d_yaw[:, None] / n, motion.d_roll[:, None] / n,
        ], axis=1).astype(np.float32)
        self.solver.pin.from_numpy(pin)
        if on_substep is None:
            self.solver.advance(n)
        else:
            for s in range(n):
                self.solver.advance(1, first=s)
                on_substep(s + 1, n)
        self.substeps_done += n
        self.steps_since_reset += 1
        faulted = np.flatnonzero(self.solver.fault.to_numpy())
        if faulted.size:
            self.nan_resets += int(faulted.size)
            self.reset(faulted)
        return faulted

    # ------------------------------------------------------------------ observations
    def particles(self) -> np.ndarray:
        """[B, N, 3] float32 particle positions, board frame, metres."""
        return self.to_board(self.solver.x.to_numpy())

    def particles_sim(self) -> np.ndarray:
        """[B, N, 3] float32 positions in sim units (for grid metrics)."""
        return self.solver.x.to_numpy()

    def velocities(self) -> np.ndarray:
        """[B, N, 3] float32 particle velocities, metres per second."""
        return (self.solver.v.to_numpy() * self.cfg.m_per_unit).astype(np.float32)

    def handle_poses(self) -> np.ndarray:
        """[B, 2, 7]: left and right handle position + quaternion wxyz, board frame."""
        return self.pin.handle_poses()

    def pin_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pin centres [B, 3] (board frame, m) and yaws [B] (rad)."""
        return self.pin.centre.copy(), self.pin.yaw.copy()

    @property
    def particle_mass(self) -> float:
        """Mass of one particle in sim units (density * volume / N)."""
        return self.cfg.material.density * self.cfg.particle_volume_m3 / self.cfg.m_per_unit ** 3
