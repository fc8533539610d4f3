"""Controllers: the flat graph batch, graph-transformer experts, the ECo-MoE mixture and the critic.

Imports torch, numpy and eco.config only (never the physics or the loop).
"""

from eco.policy.batch import BONE_FEATURE_DIM, EDGE_FEATURE_DIM, GraphBatch, RobotObservation, joint_edge_features
from eco.policy.config import (
    ACTION_ANGLES,
    MIXTURE_FORMS,
    PAPER_CRITIC,
    PAPER_EXPERTS,
    POLICY_PRESETS,
    CriticConfig,
    ExpertConfig,
    GraphEncoderConfig,
    PolicyConfig,
)
from eco.policy.critic import Critic
from eco.policy.expert import GraphTransformerExpert
from eco.policy.mixture import MixtureDistribution, MixturePolicy, action_angles, routing_diversity_loss
from eco.policy.observe import graph_batch_from_population, nearest_bones, sample_voxels

__all__ = [
    "ACTION_ANGLES", "BONE_FEATURE_DIM", "EDGE_FEATURE_DIM", "MIXTURE_FORMS", "PAPER_CRITIC", "PAPER_EXPERTS", "POLICY_PRESETS",
    "Critic",
    "CriticConfig", "ExpertConfig", "GraphBatch", "GraphEncoderConfig", "GraphTransformerExpert",
    "MixtureDistribution", "MixturePolicy", "PolicyConfig", "RobotObservation", "action_angles",
    "graph_batch_from_population", "joint_edge_features", "nearest_bones", "sample_voxels", "routing_diversity_loss",
]
