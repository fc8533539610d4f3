"""The shipped Demo 1 expert walks (CPU, 10 s): eco.run.pretrain.walk against zero action and random.

Threshold (``WalkCriterion``): over a 10 s episode the whole-body COM moves forward at least 2 body
lengths (Demo 1 at 16^3: 0.36 m along x, so 0.72 m, 7.2 cm/s) more than the better of the
zero-action and uniformly random policies, with the torso upright (<u_body, z> >= 0.9, the
pretraining reward's test) at least 80% of the control steps. Why these numbers, measured on the
CPU (8 copies, 10 s): zero action stands still (COM +0.0000 m, upright 100%); the random policy
moves the COM +0.10 m on average with a spread of 0.24 m across copies (max 0.56 m) and is upright
only 10% of the time (it tips the body over). 2 body lengths above the better reference is 3
standard deviations of the random policy's displacement above its mean, and no copy of it came
within 0.26 m of it; 80% upright excludes a body that gets there by tumbling.
"""

import json
from pathlib import Path

import pytest

from eco.run.config import EXPERTS_DIR
from eco.run.pretrain.walk import WalkCriterion, walk_report, walks

DEMO = "quadruped-radial-8dof"
EXPERT = EXPERTS_DIR / f"{DEMO}-16.pt"


MISSING = (f"{EXPERT} is missing: train it (scripts/gpu/pretrain22.sh, then scripts/gpu/unpack22.sh) or with "
           "python -m eco.run.pretrain --config configs/pretrain/demo1-16.yaml, and copy RUN/expert.pt and RUN/expert.json to that name and its .json")


# No expert ships yet (issue 22: the GPU pretraining run has not happened); these tests run as soon
# as eco/assets/experts/ holds one, and the evo-by-demo configs that name it refuse to start until then.
needs_expert = pytest.mark.skipif(not EXPERT.is_file(), reason=MISSING)


@pytest.fixture(scope="module")
def report():
    assert EXPERT.is_file(), MISSING
    return walk_report(EXPERT, DEMO, grid=16, robots=4, seconds=10.0)


@needs_expert
def test_the_demo1_expert_ships_with_its_sidecar():
    assert EXPERT.is_file(), MISSING
    sidecar = json.loads(EXPERT.with_suffix(".json").read_text())
    assert sidecar["demo"] == DEMO and sidecar["grid"] == 16 and sidecar["policy_preset"] == "reduced-4"
    assert sidecar["command"].startswith("python -m eco.run.pretrain")
    assert sidecar["validation"]["episode_return"] is not None


@needs_expert
def test_the_demo1_expert_walks(report):
    criterion = WalkCriterion()
    assert report["zero"]["com_forward"] == pytest.approx(0.0, abs=0.01)  # the reference stands still
    assert report["expert"]["frozen"] == 0
    assert report["margin_body_lengths"] >= criterion.margin_body_lengths, report
    assert report["expert"]["upright_fraction"] >= criterion.upright_fraction, report
    assert walks(report, criterion)


@needs_expert
def test_walk_criterion_refuses_a_standing_or_tumbling_body(report):
    standing = dict(report, expert=dict(report["zero"]), margin_body_lengths=0.0)
    assert not walks(standing)
    tumbling = dict(report, expert=dict(report["expert"], upright_fraction=0.1))
    assert not walks(tumbling)


def test_body_length_of_demo1_by_hand():
    from eco.morph import compile_robot, demo_design
    from eco.run.pretrain.walk import body_length

    spec = compile_robot(demo_design(DEMO, 16), voxel_size=0.04)
    # nine 4 cm voxels from foot bar to foot bar along x
    assert body_length(spec) == pytest.approx(0.36)
