"""One rig description: every config built from a rig holds that rig's pin, dough, board and rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgform.cli.bench.demos import BenchConfig
from dgform.demos.capture.config import ImportConfig
from dgform.demos.capture.synth import SynthConfig
from dgform.deploy.config import DeployConfig
from dgform.core.errors import InputError
from dgform.robot.planning.bimanual import BimanualTrajectory, PlanConfig
from dgform.robot.planning.synthetic import RollingMotion
from dgform.core.rig import RIG, Rig
from dgform.robot.controller import CartesianImpedance, ControllerConfig, track
from dgform.robot.curi import CuriScene
from dgform.sim.config import PinConfig, SceneConfig, SimConfig
from dgform.sim.render.config import RenderConfig
from dgform.task.actions import ActionConfig

CONFIGS = (PinConfig, SceneConfig, SimConfig, RenderConfig, ImportConfig, SynthConfig, BenchConfig, PlanConfig,
           RollingMotion, ActionConfig, DeployConfig)

OTHER = Rig(pin_radius_m=0.035, pin_length_m=0.36, dough_box_m=(0.32, 0.28, 0.09), board_size_m=(0.9, 0.7),
            control_rate_hz=500.0)


def box(scene: SceneConfig) -> tuple[float, float, float]:
    """The initial box a scene config samples: sides from its volume, height and x/y aspect."""
    h, a = scene.height_m[0], scene.aspect[0]
    area = scene.volume_m3 / h
    return math.sqrt(area * a), math.sqrt(area / a), h


def rig_of(rig: Rig) -> dict[str, object]:
    return {"pin_radius_m": rig.pin_radius_m, "pin_length_m": rig.pin_length_m, "dough_box_m": rig.dough_box_m,
            "dough_volume_m3": rig.dough_volume_m3, "board_size_m": rig.board_size_m,
            "control_rate_hz": rig.control_rate_hz}


def readings(rig: Rig) -> dict[str, dict[str, object]]:
    """What every config and the robot scene built from ``rig`` hold of it: quantity -> {where: value}."""
    sim, pin, dough = SimConfig.from_rig(rig), PinConfig.from_rig(rig), SceneConfig.from_rig(rig)
    bench, motion, plan = BenchConfig.from_rig(rig), RollingMotion.from_rig(rig), PlanConfig.from_rig(rig)
    render = RenderConfig.from_rig(rig)
    robot = CuriScene(rig=rig)
    capsule, handles = robot.model.geom("pin_geom").size, robot.handle_poses()
    return {
        "pin_radius_m": {
            "PinConfig": pin.radius_m, "SimConfig.pin": sim.pin.radius_m,
            "ImportConfig": ImportConfig.from_rig(rig).pin_radius_m, "BenchConfig": bench.pin_radius_m,
            "ActionConfig (step_xy_m / max_roll)": ActionConfig.from_rig(rig).step_xy_m / pin.max_roll,
            "RollingMotion (start height - dough height)": motion.height_start_m - rig.dough_box_m[2],
            "CuriScene capsule": capsule[0],
        },
        "pin_length_m": {
            "PinConfig": 2 * pin.half_length_m, "SimConfig.pin": 2 * sim.pin.half_length_m,
            "BenchConfig": 2 * bench.pin_half_length_m, "PlanConfig": plan.pin_length_m,
            "RollingMotion": motion.pin_length, "CuriScene capsule": 2 * capsule[1],
            "CuriScene handles": np.linalg.norm(handles[1, :3] - handles[0, :3]),
            "CuriScene pin_half_length": 2 * robot.pin_half_length,
        },
        "dough_box_m": {"SceneConfig": box(dough), "SimConfig.scene": box(sim.scene)},
        "dough_volume_m3": {
            "SceneConfig": dough.volume_m3, "SimConfig.scene": sim.scene.volume_m3,
            "RenderConfig": render.dough_volume_m3, "BenchConfig": bench.dough_volume_m3,
        },
        "board_size_m": {
            "RenderConfig": render.board_size_m, "SynthConfig": SynthConfig.from_rig(rig).board_size_m,
            "BenchConfig": bench.board_size_m, "CuriScene board": 2 * robot.model.geom("board").size[:2],
        },
        "control_rate_hz": {
            "PlanConfig": plan.rate_hz, "DeployConfig": DeployConfig.from_rig(rig).rate_hz,
            "CuriScene step": 1.0 / robot.model.opt.timestep,
        },
    }


def mismatches(rig: Rig) -> list[str]:
    want = rig_of(rig)
    return [f"{where}: {quantity} {value} != {want[quantity]}"
            for quantity, found in readings(rig).items() for where, value in found.items()
            if not np.allclose(value, want[quantity], rtol=1e-9, atol=0.0)]


def test_every_config_holds_the_default_rig():
    assert mismatches(RIG) == []
    for cls in CONFIGS:  # the plain defaults are the default rig's
        assert cls.from_rig(RIG) == cls(), cls.__name__


def test_a_different_rig_changes_every_config():
    assert all(not np.allclose(v, rig_of(RIG)[k]) for k, v in rig_of(OTHER).items())  # OTHER differs in all
    assert mismatches(OTHER) == []
    # the controller checks plans against the rig's rate, not a fixed 1 kHz
    times = np.arange(3) / RIG.control_rate_hz
    one_khz = BimanualTrajectory(times, np.zeros((3, 2, 7)), np.zeros((3, 2, 6)))
    with pytest.raises(InputError, match="plan at 500 Hz"):
        track(one_khz, CuriScene(rig=OTHER))


def test_the_controller_drives_the_rigs_joint_groups():
    scene = CuriScene()
    ctl = CartesianImpedance(scene, ControllerConfig(), scene.cfg.home())
    name = lambda dofs: [scene.model.joint(j).name for j in scene.model.dof_jntid[np.ravel(dofs)]]
    assert name(ctl.arm_dofs) == list(sum(RIG.arm_joints, ()))
    assert ctl.arm_dofs.shape == (len(RIG.arm_joints), len(RIG.arm_joints[0]))
    assert name(ctl.body_dofs) == list(RIG.torso_joints + RIG.head_joints)
    assert scene.joint_names == RIG.joint_names
