"""The networks: shapes for every registered policy, graph structure respected by the GCN, actions."""

from __future__ import annotations

import pytest
import torch

from dgform.core.errors import InputError
from dgform.graph.batch import Obs
from dgform.learn.networks import HeteroAgent, make_agent
from dgform.learn.config import FeatureNorm, TrainConfig
from dgform.task.actions import ActionConfig, action_from_handles, handles_from_action
from dgform.learn.gcn import GCNLayer, HeteroGCNLayer
from dgform.learn.registry import POLICIES, policy_config

B, N = 3, 50


def _obs(gen: torch.Generator) -> Obs:
    obj = torch.randn(B, 9, 4, generator=gen) * 0.05 + torch.tensor([0.0, 0.0, 0.08, 0.92])
    manip = torch.zeros(B, 2, 7)
    manip[:, :, :3] = torch.randn(B, 2, 3, generator=gen) * 0.1
    manip[:, :, 3] = 1.0
    rgbd = torch.rand(B, 4, 128, 128, generator=gen) * torch.tensor([255.0, 255, 255, 1]).view(1, 4, 1, 1)
    rgbd[:, 3, :4] = float("nan")  # depth holes
    return Obs(obj=obj, manip=manip, goal=obj[:1].expand(B, -1, -1), particles=torch.randn(B, N, 6, generator=gen) * 0.1,
               rgbd=rgbd, goal_rgbd=rgbd[:1].expand(B, -1, -1, -1))


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_every_registered_policy_gives_actions_values_and_log_probs(name):
    torch.manual_seed(0)
    agent = make_agent(policy_config(name), N, FeatureNorm(), ActionConfig())
    obs = _obs(torch.Generator().manual_seed(0))
    a, logp, ent, v = agent.act(obs)
    assert a.shape == (B, 6) and logp.shape == (B,) and ent.shape == (B,) and v.shape == (B,)
    assert torch.isfinite(torch.stack([logp, ent, v])).all()
    _, logp2, _, _ = agent.act(obs, a)
    assert torch.allclose(logp, logp2)
    assert agent.has_dynamics == POLICIES[name].model_based
    if agent.has_dynamics:
        nxt = handles_from_action(obs.manip, a, agent.action_cfg)
        assert agent.transition(obs.obj, obs.manip, nxt).shape == (B, 9, 4)


def test_hetero_layer_passes_messages_only_along_object_edges():
    """One layer: a boundary node's change reaches the centre and its two ring neighbours only
    (the manipulator nodes, connected to every object node, are unchanged)."""
    torch.manual_seed(0)
    layer = HeteroGCNLayer(4, 7, 8)
    h_obj, h_manip = torch.randn(1, 9, 4), torch.randn(1, 2, 7)
    base, _ = layer(h_obj, h_manip)
    bumped = h_obj.clone()
    bumped[0, 3] += 1.0
    out, _ = layer(bumped, h_manip)
    changed = (out - base).abs().amax(dim=-1)[0] > 1e-6
    assert changed.nonzero().flatten().tolist() == [0, 2, 3, 4]
    _, manip_out = layer(bumped, h_manip)
    assert not torch.allclose(manip_out, layer(h_obj, h_manip)[1])  # object -> manipulator edges exist


def test_gcn_is_equivariant_to_rotating_the_boundary_ring():
    torch.manual_seed(0)
    layer = GCNLayer(4, 8)
    h = torch.randn(2, 9, 4)
    perm = torch.tensor([0, 2, 3, 4, 5, 6, 7, 8, 1])  # boundary nodes shifted by one around the ring
    assert torch.allclose(layer(h[:, perm]), layer(h)[:, perm], atol=1e-6)


def test_policy_reads_the_goal_and_the_manipulator():
    torch.manual_seed(0)
    agent = HeteroAgent(policy_config("ppo-he", log_std_init=0.0), FeatureNorm(), ActionConfig(), False)
    for p in agent.policy_head.parameters():  # the default head starts near zero
        torch.nn.init.normal_(p)
    obs = _obs(torch.Generator().manual_seed(1))
    mean = agent.dist(obs).mean
    moved_goal = Obs(obj=obs.obj, manip=obs.manip, goal=obs.goal + torch.tensor([0.05, 0.0, 0.0, 0.0]))
    moved_pin = Obs(obj=obs.obj, manip=obs.manip + torch.tensor([0.0, 0.05, 0, 0, 0, 0, 0]), goal=obs.goal)
    assert not torch.allclose(agent.dist(moved_goal).mean, mean)
    assert not torch.allclose(agent.dist(moved_pin).mean, mean)


def test_actions_and_handle_poses_round_trip():
    cfg = ActionConfig()
    manip = torch.zeros(4, 2, 7)
    manip[:, 0, :3] = torch.tensor([-0.15, 0.0, 0.1])
    manip[:, 1, :3] = torch.tensor([0.15, 0.0, 0.1])
    manip[:, :, 3] = 1.0
    a = torch.tensor([[0.0, 1.0, -1.0, 0.0, 1.0, -1.0], [0.5, 0.2, 0.0, -0.5, 0.4, 0.0],
                      [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [2.0, -1.0, 1.0, 1.0, -1.0, 1.0]])
    nxt = handles_from_action(manip, a, cfg)
    xy, z = cfg.step_xy_m, 0.1 - cfg.step_z_m
    assert torch.allclose(nxt[0, :, :3], torch.tensor([[-0.15, xy, z], [0.15, xy, z]]))
    assert torch.allclose(nxt[..., 3:].norm(dim=-1), torch.ones(4, 2))
    assert torch.allclose(action_from_handles(manip, nxt, cfg), a, atol=1e-5)
    # a yawed span gets the yaw quaternion (qw, 0, 0, qz)
    assert nxt[1, 0, 6].item() > 0 and nxt[1, 0, 4:6].abs().max().item() == 0
    far = manip.clone()
    far[:, :, 1] += 1.0
    assert action_from_handles(manip, far, cfg).abs().max().item() == cfg.demo_clip


def test_configs_validate_and_round_trip():
    with pytest.raises(InputError, match="algo"):
        TrainConfig(algo="ppo-x")
    with pytest.raises(InputError, match="iterations"):
        TrainConfig(iterations=0)
    cfg = TrainConfig(algo="diffskill", envs=2)
    assert TrainConfig.from_dict(cfg.to_dict()).to_dict() == cfg.to_dict()
    assert TrainConfig(algo="dgform-il").policy.imitation == "lagrange"
    assert TrainConfig(algo="dgform-i").policy.imitation == "fixed"
    assert TrainConfig(algo="ppo-he").policy.model_based is False


def test_a_max_pooled_manipulator_node_follows_the_strongest_object_message_only():
    """``manip_pool="max"``: each hidden unit of a manipulator node's object message is the largest
    over the nine nodes, so changing a node that holds no maximum leaves the handles unchanged, which
    the mean (the paper's GCN) never does."""
    torch.manual_seed(0)
    mean, top = HeteroGCNLayer(4, 7, 8), HeteroGCNLayer(4, 7, 8, manip_pool="max")
    top.load_state_dict(mean.state_dict())
    h_obj, h_manip = torch.randn(1, 9, 4), torch.randn(1, 2, 7)
    msg = top.om(h_obj)[0]  # [9, 8]
    quiet = next(k for k in range(9) if not (msg[k] == msg.max(dim=0).values).any())
    bumped = h_obj.clone()
    bumped[0, quiet] = h_obj[0, quiet] * 0.9  # scaled: its message moves but stays below every maximum
    assert (top.om(bumped)[0, quiet] < msg.max(dim=0).values).all()
    assert torch.equal(top(bumped, h_manip)[1], top(h_obj, h_manip)[1])
    assert not torch.allclose(mean(bumped, h_manip)[1], mean(h_obj, h_manip)[1])
    assert torch.equal(top(h_obj, h_manip)[0], mean(h_obj, h_manip)[0])  # object nodes as before


def test_policy_config_values_are_checked_naming_the_file():
    cfg = TrainConfig(policy=policy_config("dgform-il", manip_pool="max"))
    assert TrainConfig.from_dict(cfg.to_dict()).policy.manip_pool == "max"
    assert TrainConfig.from_dict({"algo": "dgform-il"}).policy.manip_pool == "mean"  # older runs: the paper's
    for pol, field in (({"name": "ppo-he", "manip_pool": "sum"}, "manip_pool"),
                       ({"name": "dgform", "value_head": "next"}, "value_head")):
        with pytest.raises(InputError, match=f"run/config.json: {pol['name']}.{field}"):
            TrainConfig.from_dict({"algo": pol["name"], "policy": pol}, "run/config.json")
