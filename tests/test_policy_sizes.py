"""The paper's controllers match Table 3's parameter counts within 5%."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from eco.policy import Critic, GraphTransformerExpert, MixturePolicy, PolicyConfig
from eco.policy.config import PAPER_CRITIC, PAPER_EXPERTS
from eco.policy.sizes import expert_parameter_count, parameter_count, size_rows

#: The bar: each count within 5% of Table 3's (written here, not read from eco.policy.sizes).
TOLERANCE = 0.05
#: Table 3 of the paper: one expert's parameters for K experts, the critic's, and the policy's total
#: (as printed; 8 x 0.304M rounds to 2.432M, the table says 2.439M).
PAPER_EXPERT_PARAMETERS = {1: 2_563_000, 2: 1_168_000, 4: 597_000, 8: 304_000}
PAPER_CRITIC_PARAMETERS = 2_038_000
PAPER_POLICY_PARAMETERS = {1: 2_563_000, 2: 2_337_000, 4: 2_388_000, 8: 2_439_000}
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("expert_count", [1, 2, 4, 8])
def test_expert_sizes_match_the_paper(expert_count):
    count = expert_parameter_count(PAPER_EXPERTS[expert_count])
    assert abs(count / PAPER_EXPERT_PARAMETERS[expert_count] - 1) <= TOLERANCE, count


def test_critic_size_matches_the_paper_for_every_variant():
    counts = {k: parameter_count(_meta(lambda k=k: MixturePolicy(PolicyConfig.paper(k)))) for k in PAPER_EXPERTS}
    critic = parameter_count(_meta(lambda: Critic(PAPER_CRITIC)))
    assert abs(critic / PAPER_CRITIC_PARAMETERS - 1) <= TOLERANCE, critic
    for k, total in counts.items():
        # The mixture is K experts plus the gate (512 * K + K); its critic is the same for every K.
        assert total == k * expert_parameter_count(PAPER_EXPERTS[k]) + 513 * k
        assert PolicyConfig.paper(k).critic == PAPER_CRITIC


def test_the_size_command_gates_on_the_same_bar_and_table():
    from eco.policy import config, sizes

    assert sizes.TOLERANCE == TOLERANCE
    assert config.PAPER_EXPERT_PARAMETERS == PAPER_EXPERT_PARAMETERS and config.PAPER_CRITIC_PARAMETERS == PAPER_CRITIC_PARAMETERS
    assert config.PAPER_POLICY_PARAMETERS == PAPER_POLICY_PARAMETERS


def test_meta_count_equals_a_real_module():
    config = PAPER_EXPERTS[8]
    assert expert_parameter_count(config) == parameter_count(GraphTransformerExpert(config))


def test_size_table_command_prints_every_variant():
    out = subprocess.run([sys.executable, "-m", "eco.cli", "sizes"], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    for k in (1, 2, 4, 8):
        assert any(line.split()[:1] == [str(k)] for line in out.splitlines())
    assert "2.038M" in out
    assert all(abs(row["expert"] / row["paper_expert"] - 1) <= TOLERANCE for row in size_rows())


def _meta(build):
    with torch.device("meta"):
        return build()


# ---- the reduced presets (issue 17): the paper's proportions at a CPU-sized scale -----------------------
def test_reduced_presets_keep_the_papers_proportions():
    from eco.policy.config import REDUCED_CRITIC, REDUCED_EXPERTS, PolicyConfig
    from eco.policy.sizes import critic_parameter_count

    totals = {k: k * expert_parameter_count(REDUCED_EXPERTS[k]) for k in REDUCED_EXPERTS}
    for k, total in totals.items():
        # total actor parameters relative to the 1-expert total, as in Table 3 (2.337/2.563, ...) within 5%
        ratio, paper = total / totals[1], PAPER_POLICY_PARAMETERS[k] / PAPER_POLICY_PARAMETERS[1]
        assert abs(ratio / paper - 1) <= TOLERANCE, (k, ratio, paper)
        # and within 5% of each other, as the paper's are
        assert abs(total / totals[1] - 1) <= 0.1, (k, total)
        config = PolicyConfig.reduced(k)
        assert config.expert_count == k and config.critic == REDUCED_CRITIC
        assert parameter_count(_meta(lambda config=config: MixturePolicy(config))) == total + 513 * k
    # the critic is the same for every K, in about the paper's proportion to the 1-expert policy (2.038/2.563)
    assert abs(critic_parameter_count(REDUCED_CRITIC) / totals[1] / (PAPER_CRITIC_PARAMETERS / PAPER_EXPERT_PARAMETERS[1]) - 1) <= 0.05
    assert totals[1] < PAPER_EXPERT_PARAMETERS[1] / 10  # a CPU-sized controller


def test_reduced_presets_are_run_presets():
    from eco.run.config import POLICY_PRESETS, RunConfig, policy_config

    for k in (1, 2, 4, 8):
        assert f"reduced-{k}" in POLICY_PRESETS
        config = policy_config(RunConfig(policy_preset=f"reduced-{k}"), latent_dim=512)
        assert config.expert_count == k and config.expert.encoder.voxel_pooling == "sparse"
    out = subprocess.run([sys.executable, "-m", "eco.cli", "sizes", "--reduced"], capture_output=True, text=True, check=True,
                         cwd=ROOT).stdout
    assert "0.127M" in out and "0.105M" in out
