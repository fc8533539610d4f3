"""The shipped Demo 1 expert walks (CPU, 10 s): eco.run.pretrain.walk against zero action and random.

Threshold (written below as MARGIN_BODY_LENGTHS, UPRIGHT_FRACTION and ETA_COS, not read from
``WalkCriterion``, whose defaults a test checks against them): over a 10 s episode the whole-body
COM moves forward at least 2 body lengths (Demo 1 at 16^3: 0.36 m along x, so 0.72 m, 7.2 cm/s)
more than the better of the zero-action and uniformly random policies, with the torso upright (<u_body, z> >= 0.9, the
pretraining reward's test) at least 80% of the control steps. Why these numbers, measured on the
CPU (8 copies, 10 s, 2026-12-17): zero action stands still (COM +0.0000 m, upright 100%); the random
policy moves the COM +0.10 to +0.16 m on average with a spread of 0.24 m across copies (max 0.56 m)
and is upright only 10-11% of the time (it tips the body over). 2 body lengths above the better
reference is 3 standard deviations of the random policy's displacement above its mean, and no copy
of it came within 0.26 m of it; 80% upright excludes a body that gets there by tumbling. The shipped
expert (configs/pretrain/demo1-16.yaml, gait warm start then PPO) moved +1.50 m, upright 100%:
3.7 body lengths above random.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from eco.run.config import EXPERTS_DIR
from eco.run.pretrain.walk import WalkCriterion, walk_report, walks

DEMO = "quadruped-radial-8dof"
EXPERT = EXPERTS_DIR / f"{DEMO}-16.pt"


#: The walking bar (see the module docstring): forward COM margin over the better reference [body
#: lengths], least upright fraction of the control steps, and the uprightness cosine threshold.
MARGIN_BODY_LENGTHS, UPRIGHT_FRACTION, ETA_COS = 2.0, 0.8, 0.9

MISSING = (f"{EXPERT} is missing: train it (scripts/gpu/pretrain_demo_experts.sh, then scripts/gpu/unpack_demo_experts.sh) or with "
           "python -m eco.run.pretrain --config configs/pretrain/demo1-16.yaml, and copy RUN/expert.pt and RUN/expert.json "
           "to that name and its .json")


# The three 16^3 experts ship (eco/assets/experts/, issue 22): a missing one is a failure, not a skip.
@pytest.fixture(scope="module")
def report():
    assert EXPERT.is_file(), MISSING
    return walk_report(EXPERT, DEMO, grid=16, robots=4, seconds=10.0, eta_cos=ETA_COS)


def test_the_demo1_expert_ships_with_its_sidecar():
    assert EXPERT.is_file(), MISSING
    sidecar = json.loads(EXPERT.with_suffix(".json").read_text())
    assert sidecar["demo"] == DEMO and sidecar["grid"] == 16 and sidecar["policy_preset"] == "reduced-4"
    assert sidecar["command"].startswith("python -m eco.run.pretrain")
    assert sidecar["validation"]["episode_return"] is not None


def test_the_demo1_expert_walks(report):
    assert report["zero"]["com_forward"] == pytest.approx(0.0, abs=0.01)  # the reference stands still
    assert report["expert"]["frozen"] == 0
    assert report["margin_body_lengths"] >= MARGIN_BODY_LENGTHS, report
    assert report["expert"]["upright_fraction"] >= UPRIGHT_FRACTION, report
    assert walks(report, WalkCriterion(MARGIN_BODY_LENGTHS, UPRIGHT_FRACTION, ETA_COS))


def test_walk_criterion_defaults_are_the_bar():
    """``walks(report)`` and ``eco pretrain walk`` judge by the defaults: the bar above."""
    assert WalkCriterion() == WalkCriterion(margin_body_lengths=MARGIN_BODY_LENGTHS, upright_fraction=UPRIGHT_FRACTION,
                                            eta_cos=ETA_COS)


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


REPRO_CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "repro"
MATRIX = sorted(REPRO_CONFIGS.glob("upright-*-demo*.yaml"))
#: One tiny generation: 2 designs + 1 elite, 0.3 s episodes, one PPO step of 8 samples (the configs'
#: controller, reduced-4, and their demo blocks stay as they are).
TINY_GENERATION = {"generations": 1, "episode_seconds": 0.3, "voxel_samples": 32,
                   "evo": {"population_size": 2, "elite_count": 1},
                   "ppo": {"learning_epochs": 1, "batch_size": 8, "steps_per_epoch": 1}}


def test_the_reduced_matrix_is_the_papers_three_by_three():
    names = {p.stem for p in MATRIX}
    assert names == {f"upright-{v}-demo{n}" for v in ("pretrainonly", "predesignonly", "costeering") for n in (1, 2, 3)}


@pytest.mark.parametrize("path", [p for p in MATRIX if "predesignonly" not in p.stem], ids=lambda p: p.stem)
def test_each_reduced_matrix_config_freezes_its_shipped_expert_in(path, tmp_path):
    """Every PretrainOnly and CoSteering config starts a run whose expert 0 is its demo's shipped
    expert, frozen, bit for bit."""
    from eco import statefile
    from eco.policy.expert import EXPERT_FILE_FORMAT
    from eco.run.config import load_run_config, shipped_expert
    from eco.run.loop import Run

    config = load_run_config(path, TINY_GENERATION)
    expert = EXPERTS_DIR / f"{config.demo.name}-16.pt"
    assert expert.is_file(), f"{expert} does not ship: train it with configs/pretrain/demoN-16.yaml (its sidecar's command)"
    assert config.demo.pretrained_expert == "shipped" and shipped_expert(config.demo.name, 16) == expert
    run = Run.start(config, tmp_path / "run")
    try:
        shipped = statefile.read(expert, EXPERT_FILE_FORMAT)["state_dict"]
        loaded = run.policy.experts[0].state_dict()
        assert shipped.keys() == loaded.keys()
        assert all(torch.equal(shipped[k], loaded[k]) for k in shipped)
        assert not any(p.requires_grad for p in run.policy.experts[0].parameters())
    finally:
        run.dir.release()


def test_a_costeering_generation_runs_with_the_shipped_expert(tmp_path):
    """One tiny generation of the Demo 1 CoSteering config: the frozen expert's gate weight c is
    each design's compatibility and the expert does not move."""
    from eco.run.config import load_run_config
    from eco.run.loop import Run

    config = load_run_config(REPRO_CONFIGS / "upright-costeering-demo1.yaml", TINY_GENERATION)
    run = Run.start(config, tmp_path / "run")
    before = {k: v.clone() for k, v in run.policy.experts[0].state_dict().items()}
    history = run.run()
    assert len(history) == 1
    c = np.array(history[0]["routing"], dtype=float)[:, 0]
    assert np.all((c > 0) & (c < 1))
    after = run.policy.experts[0].state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
