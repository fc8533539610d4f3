"""The paper's controllers match Table 3's parameter counts within 5%."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from eco.policy import Critic, GraphTransformerExpert, MixturePolicy, paper_policy_config
from eco.policy.config import PAPER_CRITIC, PAPER_CRITIC_PARAMETERS, PAPER_EXPERT_PARAMETERS, PAPER_EXPERTS
from eco.policy.sizes import TOLERANCE, expert_parameter_count, parameter_count, size_rows


@pytest.mark.parametrize("expert_count", [1, 2, 4, 8])
def test_expert_sizes_match_the_paper(expert_count):
    count = expert_parameter_count(PAPER_EXPERTS[expert_count])
    assert abs(count / PAPER_EXPERT_PARAMETERS[expert_count] - 1) <= TOLERANCE, count


def test_critic_size_matches_the_paper_for_every_variant():
    counts = {k: parameter_count(_meta(lambda: MixturePolicy(paper_policy_config(k)))) for k in PAPER_EXPERTS}
    critic = parameter_count(_meta(lambda: Critic(PAPER_CRITIC)))
    assert abs(critic / PAPER_CRITIC_PARAMETERS - 1) <= TOLERANCE, critic
    for k, total in counts.items():
        # The mixture is K experts plus the gate (512 * K + K); its critic is the same for every K.
        assert total == k * expert_parameter_count(PAPER_EXPERTS[k]) + 513 * k
        assert paper_policy_config(k).critic == PAPER_CRITIC


def test_meta_count_equals_a_real_module():
    config = PAPER_EXPERTS[8]
    assert expert_parameter_count(config) == parameter_count(GraphTransformerExpert(config))


def test_size_table_command_prints_every_variant():
    out = subprocess.run([sys.executable, "-m", "eco.policy.sizes"], capture_output=True, text=True, check=True).stdout
    for k in (1, 2, 4, 8):
        assert any(line.split()[:1] == [str(k)] for line in out.splitlines())
    assert "2.038M" in out
    assert all(abs(row["expert"] / row["paper_expert"] - 1) <= TOLERANCE for row in size_rows())


def _meta(build):
    with torch.device("meta"):
        return build()
