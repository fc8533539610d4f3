"""The two readings of Eq. 4 (``PolicyConfig.mixture_form``), checked against brute-force
enumeration of every joint action of small robots: log-probabilities, sampling frequencies, the
entropy bounds and the whole-action mode; the forms agree when one expert has all the weight."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import torch
from scipy import stats

from eco.config import ConfigError, from_dict, parse_overrides
from eco.policy import MixtureDistribution, MixturePolicy, PolicyConfig
from eco.policy.synthetic import random_batch

torch.set_num_threads(1)

ACTIONS = 5


def _policy(form, expert_count=3, seed=0):
    torch.manual_seed(seed)
    return MixturePolicy(dataclasses.replace(PolicyConfig.tiny(expert_count=expert_count, latent_dim=4), mixture_form=form))


def _batch(seed=0, latent_dim=4):
    """Two robots with 2 and 3 joints (3 and 4 bones)."""
    g = torch.Generator().manual_seed(seed)
    for _ in range(100):
        batch = random_batch(g, 2, latent_dim, bone_range=(3, 4), voxel_range=(5, 8))
        if sorted(batch.joint_count.tolist()) == [2, 3]:
            return batch
    raise AssertionError("no batch of 2 and 3 joints drawn")


def _spread_gate(policy, seed=0):
    """Experts that disagree (random last-layer biases of scale 2) and gate weights away from
    uniform, so that the two forms differ clearly (freshly built experts are near uniform)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        policy.gate.weight.mul_(4.0)
        for expert in policy.experts:
            expert.head[-1].bias.copy_(2.0 * torch.randn(ACTIONS, generator=g))


def _rows(dist, robot):
    return torch.nonzero(dist.joint_robot == robot).flatten()


def _enumerate(dist, robot):
    """Brute force over the A^J actions of ``robot`` in float64: (actions, whole-action mixture
    probabilities, per-joint-form probabilities)."""
    rows = _rows(dist, robot)
    expert = dist.expert_log_probs.detach().double().exp()[:, rows]  # (K, j, A)
    w = dist.gate_weights.detach().double()[robot]  # (K,)
    actions, whole, per_joint = [], [], []
    for a in itertools.product(range(ACTIONS), repeat=len(rows)):
        experts = [math.prod(float(expert[k, j, a[j]]) for j in range(len(rows))) for k in range(len(w))]
        actions.append(a)
        whole.append(sum(float(w[k]) * experts[k] for k in range(len(w))))
        per_joint.append(math.prod(sum(float(w[k] * expert[k, j, a[j]]) for k in range(len(w))) for j in range(len(rows))))
    return actions, np.array(whole), np.array(per_joint)


def _log_prob_of(dist, robot, action):
    full = torch.zeros(dist.joint_robot.shape[0], dtype=torch.int64)
    full[_rows(dist, robot)] = torch.tensor(action)
    return float(dist.log_prob(full)[robot])


def _entropy(p):
    return float(-(p * np.log(p)).sum())


@pytest.mark.parametrize("form", ["per_joint", "whole_action"])
def test_log_probs_equal_brute_force_enumeration(form):
    policy = _policy(form)
    _spread_gate(policy)
    with torch.no_grad():
        dist = policy(_batch())
    assert dist.form == form
    for robot in range(2):
        actions, whole, per_joint = _enumerate(dist, robot)
        expected = whole if form == "whole_action" else per_joint
        assert expected.sum() == pytest.approx(1.0, abs=1e-6)  # float32 inputs
        got = np.exp([_log_prob_of(dist, robot, a) for a in actions])
        assert got.sum() == pytest.approx(1.0, abs=1e-4)
        assert np.allclose(got, expected, rtol=1e-4, atol=1e-7)
        # the two forms are different distributions with the same per-joint marginals
        assert np.abs(whole - per_joint).max() > 1e-3
        rows = _rows(dist, robot)
        marginal = np.zeros((len(rows), ACTIONS))
        for a, p in zip(actions, whole):
            for j in range(len(rows)):
                marginal[j, a[j]] += p
        assert np.allclose(marginal, dist.joint_probs[rows].double().numpy(), atol=1e-6)


def test_the_forms_agree_when_one_expert_has_all_the_weight():
    batch = _batch()
    dists = {}
    for form in ("per_joint", "whole_action"):
        policy = _policy(form)
        with torch.no_grad():
            policy.gate.weight.zero_()
            policy.gate.bias.copy_(torch.tensor([-1e4, 0.0, -1e4]))  # w = (0, 1, 0) in float32
            dists[form] = policy(batch)
    per_joint, whole = dists["per_joint"], dists["whole_action"]
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        actions = torch.randint(0, ACTIONS, (batch.total_joint_count,), generator=g)
        # exactly: log w = (-1e4, 0, -1e4) rounds every other expert's term of the logsumexp to 0
        assert torch.equal(per_joint.log_prob(actions), whole.log_prob(actions))
    assert torch.equal(per_joint.entropy(), whole.entropy())
    lower, upper = whole.entropy_bounds()
    assert torch.allclose(lower, upper, atol=1e-5)  # H(w) = 0: the bounds meet
    assert torch.equal(per_joint.mode(), whole.mode())
    assert torch.equal(whole.mode(), whole.expert_log_probs[1].argmax(dim=1))


def _repeated(dist, robot, copies):
    """``copies`` copies of one robot of ``dist`` as one distribution (to draw many samples at once)."""
    rows = _rows(dist, robot)
    joints = len(rows)
    return MixtureDistribution(
        joint_log_probs=dist.joint_log_probs[rows].repeat(copies, 1),
        expert_log_probs=dist.expert_log_probs[:, rows].repeat(1, copies, 1),
        gate_weights=dist.gate_weights[robot : robot + 1].repeat(copies, 1),
        joint_robot=torch.arange(copies).repeat_interleave(joints),
        log_gate_weights=dist.log_gate_weights[robot : robot + 1].repeat(copies, 1),
        form=dist.form,
    )


@pytest.mark.parametrize("form", ["per_joint", "whole_action"])
def test_sampling_frequencies_match_the_probabilities(form):
    policy = _policy(form)
    _spread_gate(policy)
    with torch.no_grad():
        dist = policy(_batch())
    robot = int(torch.argmin(torch.bincount(dist.joint_robot)))  # the 2-joint robot: 25 outcomes
    actions, whole, per_joint = _enumerate(dist, robot)
    expected = whole if form == "whole_action" else per_joint
    other = per_joint if form == "whole_action" else whole
    copies = 40_000
    draws = _repeated(dist, robot, copies).sample(torch.Generator().manual_seed(7)).view(copies, 2)
    counts = np.bincount((draws[:, 0] * ACTIONS + draws[:, 1]).numpy(), minlength=ACTIONS**2)
    assert [a[0] * ACTIONS + a[1] for a in actions] == list(range(ACTIONS**2))
    statistic, p_value = stats.chisquare(counts, copies * expected / expected.sum())  # float32 rounding
    assert p_value > 1e-3, (statistic, p_value)
    # and the test has the power to tell the two forms apart
    assert stats.chisquare(counts, copies * other / other.sum())[1] < 1e-6
    # the same seed gives the same draws
    again = _repeated(dist, robot, copies).sample(torch.Generator().manual_seed(7)).view(copies, 2)
    assert torch.equal(draws, again)


def test_whole_action_sampling_drives_each_robot_from_one_expert():
    """With experts that are (nearly) deterministic and disagree, every sampled action of a robot
    is one expert's mode, never a mixture of two experts' choices across its joints."""
    joints, copies, experts = 3, 2000, 2
    expert_log_probs = torch.full((experts, joints * copies, ACTIONS), -30.0)
    expert_log_probs[0, :, 0] = 0.0  # expert 0 picks action 0 everywhere
    expert_log_probs[1, :, 4] = 0.0  # expert 1 picks action 4 everywhere
    expert_log_probs = torch.log_softmax(expert_log_probs, dim=2)
    gate = torch.tensor([[0.5, 0.5]]).repeat(copies, 1)
    joint_robot = torch.arange(copies).repeat_interleave(joints)
    joint_log_probs = torch.logsumexp(torch.log(gate)[joint_robot].t().unsqueeze(2) + expert_log_probs, dim=0)
    dist = MixtureDistribution(joint_log_probs, expert_log_probs, gate, joint_robot, form="whole_action")
    draws = dist.sample(torch.Generator().manual_seed(0)).view(copies, joints)
    assert ((draws == 0).all(dim=1) | (draws == 4).all(dim=1)).all()
    assert 0.45 < float((draws[:, 0] == 0).float().mean()) < 0.55
    mixed = dataclasses.replace(dist, form="per_joint").sample(torch.Generator().manual_seed(0)).view(copies, joints)
    assert not ((mixed == 0).all(dim=1) | (mixed == 4).all(dim=1)).all()


def test_entropy_bounds_hold_against_brute_force_entropy():
    for seed in range(3):
        policy = _policy("whole_action", seed=seed)
        _spread_gate(policy)
        batch = _batch(seed)
        dist = policy(batch)
        lower, upper = dist.entropy_bounds()
        assert torch.equal(dist.entropy(), lower)
        lower, upper = lower.detach(), upper.detach()
        w = dist.gate_weights.detach().double()
        for robot in range(2):
            actions, whole, per_joint = _enumerate(dist, robot)
            exact = _entropy(whole)
            assert float(lower[robot]) <= exact + 1e-5
            assert exact <= float(upper[robot]) + 1e-5
            assert float(upper[robot]) <= _entropy(per_joint) + 1e-5  # subadditivity: H(whole) <= sum_j H(p_j)
            gate_entropy = float(-(w[robot] * w[robot].log()).sum())
            assert float(upper[robot]) <= float(lower[robot]) + gate_entropy + 1e-5
            assert exact < _entropy(per_joint) - 1e-4  # the forms' entropies differ
        # the bonus is differentiable and reaches the gate and every expert
        dist.entropy().sum().backward()
        assert policy.gate.weight.grad is not None and torch.isfinite(policy.gate.weight.grad).all()
        for expert in policy.experts:
            grads = [p.grad for p in expert.parameters() if p.grad is not None]
            assert grads and all(torch.isfinite(g).all() for g in grads)
    # the per-joint form's entropy is exact
    policy = _policy("per_joint")
    _spread_gate(policy)
    with torch.no_grad():
        dist = policy(_batch())
    for robot in range(2):
        assert float(dist.entropy()[robot]) == pytest.approx(_entropy(_enumerate(dist, robot)[2]), abs=1e-4)


def _hand_distribution(expert_probs, gate):
    """A one-robot whole-action distribution from per-expert, per-joint probabilities (K, J, A)."""
    expert_log_probs = torch.log(torch.as_tensor(expert_probs, dtype=torch.float32))
    gate = torch.as_tensor([gate], dtype=torch.float32)
    joint_robot = torch.zeros(expert_log_probs.shape[1], dtype=torch.int64)
    joint_log_probs = torch.logsumexp(torch.log(gate)[joint_robot].t().unsqueeze(2) + expert_log_probs, dim=0)
    return MixtureDistribution(joint_log_probs, expert_log_probs, gate, joint_robot, form="whole_action")


def test_whole_action_mode_is_the_best_expert_mode_not_the_marginal_argmax():
    """Expert A (w 0.6): joint 1 takes action 0, joint 2 is uniform. Expert B (w 0.4): both joints
    take action 1. pi(1, 1) = 0.6 * 0 * 0.2 + 0.4 = 0.4 is the mode; the marginal argmax (0, 1)
    has 0.6 * 0.2 = 0.12, the highest-weight expert's mode (0, 0) also 0.12."""
    eps = 1e-6  # no exact zeros (0 * log 0 would be NaN in the entropy)
    a1 = [1 - 4 * eps, eps, eps, eps, eps]
    uniform = [0.2] * 5
    b = [eps, 1 - 4 * eps, eps, eps, eps]
    dist = _hand_distribution([[a1, uniform], [b, b]], [0.6, 0.4])
    assert dist.joint_log_probs.argmax(dim=1).tolist() == [0, 1]
    assert dist.mode().tolist() == [1, 1]
    assert math.exp(float(dist.log_prob(torch.tensor([1, 1])))) == pytest.approx(0.4, abs=1e-4)
    assert math.exp(float(dist.log_prob(torch.tensor([0, 1])))) == pytest.approx(0.12, abs=1e-4)
    # per-joint form: the product of the marginals, whose mode is the marginal argmax
    assert dataclasses.replace(dist, form="per_joint").mode().tolist() == [0, 1]


def test_whole_action_mode_is_within_a_factor_k_of_the_exact_mode():
    for seed in range(4):
        policy = _policy("whole_action", seed=seed)
        _spread_gate(policy)
        with torch.no_grad():
            dist = policy(_batch(seed))
        mode = dist.mode()
        candidates = dist.expert_log_probs.argmax(dim=2)
        for robot in range(2):
            actions, whole, _ = _enumerate(dist, robot)
            rows = _rows(dist, robot)
            chosen = tuple(mode[rows].tolist())
            p_chosen = whole[actions.index(chosen)]
            # the best of the experts' modes, by brute force
            expert_modes = [tuple(candidates[k, rows].tolist()) for k in range(candidates.shape[0])]
            assert p_chosen == pytest.approx(max(whole[actions.index(m)] for m in expert_modes), rel=1e-9)
            assert p_chosen >= whole.max() / candidates.shape[0]


def test_the_form_is_a_config_choice_reachable_from_run_configs():
    from eco.run.config import load_run_config, policy_config

    assert PolicyConfig().mixture_form == "per_joint"
    config = load_run_config(overrides=parse_overrides(["policy.mixture_form=whole_action"]))
    assert policy_config(config, 8).mixture_form == "whole_action"
    assert policy_config(load_run_config(), 8).mixture_form == "per_joint"
    with pytest.raises(ConfigError, match="mixture_form"):
        from_dict(PolicyConfig, {"mixture_form": "per_robot"})
    with pytest.raises(ValueError, match="mixture_form"):
        PolicyConfig(mixture_form="per_robot")


@pytest.mark.slow
def test_ppo_acts_and_learns_with_the_whole_action_form():
    from eco.rl.toy import toy_configs, train_toy

    policy_config, ppo_config = toy_configs(expert_count=4, diversity_weight=0.05)
    policy_config = dataclasses.replace(policy_config, mixture_form="whole_action")
    result, learner = train_toy(policy_config, ppo_config, updates=40, robot_count=32, seed=0)
    assert result.final_success > 0.9
    batch = _batch(latent_dim=policy_config.latent_dim)
    step = learner.act(batch)
    with torch.no_grad():
        assert torch.allclose(step.log_probs, learner.policy(batch).log_prob(step.actions))
