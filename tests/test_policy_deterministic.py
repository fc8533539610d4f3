"""The deterministic (sorted-segment) form of the segment ops: the same values and gradients as
the scatters, hand-checked small cases, no scatter in its path, and the run config's switch."""

from __future__ import annotations

import math

import pytest
import torch

from eco.policy import MixturePolicy, PolicyConfig, segment
from eco.policy.segment import (
    deterministic_segments,
    is_deterministic,
    segment_max,
    segment_mean,
    segment_softmax,
    segment_sum,
    set_deterministic,
)
from eco.policy.synthetic import random_batch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _default_form():
    set_deterministic(False)
    yield
    set_deterministic(False)


def test_hand_values_in_the_deterministic_form():
    values = torch.tensor([1.0, 2.0, 3.0, -4.0], requires_grad=True)
    index = torch.tensor([2, 0, 0, 2])  # unsorted on purpose; segment 1 is empty
    with deterministic_segments():
        assert segment_sum(values, index, 3).tolist() == [5.0, 0.0, -3.0]
        assert segment_max(values, index, 3).tolist() == [3.0, 0.0, 1.0]
        assert segment_mean(values, index, 3).tolist() == [2.5, 0.0, -1.5]
        soft = segment_softmax(values, index, 3)
        e2, e3 = math.exp(2.0), math.exp(3.0)
        assert soft[1:3].tolist() == pytest.approx([e2 / (e2 + e3), e3 / (e2 + e3)])
        assert soft[[0, 3]].tolist() == pytest.approx([1 / (1 + math.exp(-5.0)), math.exp(-5.0) / (1 + math.exp(-5.0))])
        # d/dv of sum_s s * segment_sum(v)_s: each row gets its segment's weight
        (segment_sum(values, index, 3) * torch.tensor([1.0, 10.0, 100.0])).sum().backward()
    assert values.grad.tolist() == [100.0, 1.0, 1.0, 100.0]


def test_max_gradient_is_split_among_ties_in_the_deterministic_form():
    values = torch.tensor([[2.0, 1.0], [2.0, 3.0], [1.0, -1.0]], requires_grad=True)
    index = torch.tensor([0, 0, 1])
    with deterministic_segments():
        segment_max(values, index, 2).sum().backward()
    assert values.grad.tolist() == [[0.5, 0.0], [0.5, 1.0], [1.0, 1.0]]


@pytest.mark.parametrize("shape", [(300,), (300, 5), (300, 2, 3)])
def test_deterministic_form_matches_the_scatters_on_random_inputs(shape):
    g = torch.Generator().manual_seed(len(shape))
    values = torch.randn(*shape, generator=g, dtype=torch.float64)
    index = torch.randint(0, 40, (shape[0],), generator=g)
    index[index == 7] = 8  # an empty segment
    weights = torch.randn(40, *shape[1:], generator=g, dtype=torch.float64)
    row_weights = torch.randn(*shape, generator=g, dtype=torch.float64)
    results = {}
    for deterministic in (False, True):
        v = values.clone().requires_grad_()
        with deterministic_segments(deterministic):
            outs = [segment_sum(v, index, 40), segment_max(v, index, 40), segment_mean(v, index, 40),
                    segment_softmax(v, index, 40)]
            loss = sum((o * w).sum() for o, w in zip(outs[:3], (weights, weights, weights))) + (outs[3] * row_weights).sum()
            loss = loss + (segment_sum(outs[3] ** 2, index, 40) * weights).sum()  # softmax rows summed again
            loss.backward()
        results[deterministic] = [o.detach() for o in outs] + [v.grad]
    assert results[False][1][7].abs().max() == 0 and results[True][1][7].abs().max() == 0
    for name, a, b in zip(("sum", "max", "mean", "softmax", "gradient"), results[False], results[True]):
        assert torch.allclose(a, b, rtol=1e-12, atol=1e-12), name
    # the softmax of every non-empty segment sums to one in both forms
    sums = segment_sum(results[True][3], index, 40)
    occupied = torch.bincount(index, minlength=40) > 0
    assert torch.allclose(sums[occupied], torch.ones_like(sums[occupied]))


def test_custom_functions_pass_gradcheck():
    g = torch.Generator().manual_seed(3)
    values = torch.randn(20, 3, generator=g, dtype=torch.float64, requires_grad=True)
    per_segment = torch.randn(6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    index = torch.randint(0, 6, (20,), generator=g)
    assert torch.autograd.gradcheck(lambda v: segment._SortedSum.apply(v, index, 6), (values,))
    assert torch.autograd.gradcheck(lambda p: segment._Broadcast.apply(p, index), (per_segment,))


def test_deterministic_form_calls_no_scatter(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a scatter ran in the deterministic form")

    monkeypatch.setattr(torch.Tensor, "index_add", refuse)
    monkeypatch.setattr(torch.Tensor, "scatter_reduce", refuse)
    values = torch.randn(50, 4, requires_grad=True)
    index = torch.randint(0, 9, (50,))
    with deterministic_segments():
        out = segment_sum(values, index, 9).sum() + segment_max(values, index, 9).sum()
        out = out + segment_softmax(values[:, 0], index, 9).pow(2).sum()
        out.backward()
    with pytest.raises(AssertionError, match="scatter ran"):
        segment_sum(values, index, 9)


def test_sorted_segments_are_reused_per_index_tensor_until_it_changes():
    index = torch.tensor([1, 0, 1, 2])
    values = torch.tensor([1.0, 2.0, 4.0, 8.0])
    with deterministic_segments():
        assert segment_sum(values, index, 3).tolist() == [2.0, 5.0, 8.0]
        first = segment._sorted(index, 3)
        assert segment._sorted(index, 3)[0] is first[0]  # cached
        index[3] = 0  # in place: the version counter moves, the cache must not answer
        assert segment_sum(values, index, 3).tolist() == [10.0, 5.0, 0.0]
        assert segment._sorted(index, 3)[0] is not first[0]
        key = (id(index), 3)
        assert key in segment._SORT_CACHE
        del index
        assert key not in segment._SORT_CACHE  # freed with its index


def test_out_of_range_index_is_refused_with_a_message():
    with deterministic_segments(), pytest.raises(IndexError, match=r"out of range \[0, 3\)"):
        segment_sum(torch.ones(3), torch.tensor([0, 1, 3]), 3)


def test_switch_restores_the_previous_form_and_cudnn_flags():
    assert not is_deterministic()
    with deterministic_segments():
        assert is_deterministic() and torch.backends.cudnn.deterministic
        with deterministic_segments(False):
            assert not is_deterministic()
        assert is_deterministic()
    assert not is_deterministic() and not torch.backends.cudnn.deterministic
    with pytest.raises(TypeError, match="True or False"):
        set_deterministic("yes")


def test_controller_gives_the_same_actions_and_gradients_in_both_forms():
    g = torch.Generator().manual_seed(0)
    batch = random_batch(g, robot_count=3, latent_dim=4)
    torch.manual_seed(0)
    policy = MixturePolicy(PolicyConfig.tiny(expert_count=2, latent_dim=4))
    results = {}
    for deterministic in (False, True):
        policy.zero_grad()
        with deterministic_segments(deterministic):
            distribution = policy(batch)
            loss = distribution.log_prob(distribution.mode()).sum() + distribution.entropy().sum()
            loss.backward()
        results[deterministic] = (distribution.mode(), loss.detach(),
                                  [p.grad.clone() for p in policy.parameters() if p.grad is not None])
    assert torch.equal(results[False][0], results[True][0])
    assert torch.allclose(results[False][1], results[True][1], rtol=1e-5)
    assert len(results[False][2]) == len(results[True][2]) > 0
    for a, b in zip(results[False][2], results[True][2]):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)


def test_run_config_switches_the_form(tmp_path):
    from pathlib import Path

    from eco.run.config import load_run_config
    from eco.run.loop import Run

    smoke = Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml"
    config = load_run_config(smoke, {"deterministic": True})
    assert config.deterministic is True
    Run.start(config, tmp_path / "run")
    assert is_deterministic()
    Run.start(load_run_config(smoke), tmp_path / "default")
    assert not is_deterministic()
