"""The gait warm start of pretraining (``eco.run.pretrain.gait``): the gait's targets by hand, the
search's score of a still gait in closed form (Eq. 10 of a body that stands), the imitation
learning the gait's actions, the warm start written once and resumed bit for bit, and off by default."""

import json

import numpy as np
import pytest

from eco.run.pretrain import load_pretrain_config
from eco.run.pretrain.gait import OpenLoopGait, draw_gaits, nearest_action, score_gaits, search_gait, warm_start_seeds
from eco.run.pretrain.trainer import Pretraining
from pretrain_helpers import TINY, expert_tensors, read_checkpoint, scientific

#: TINY with a warm start: 4 candidate gaits of 0.5 s, imitation on 0.5 s, 80 Adam steps
WARM = dict(TINY, iterations=2, warm_start={"candidates": 4, "search_copies": 2, "search_seconds": 0.5,
                                            "imitation_seconds": 0.5, "steps": 80, "batch_size": 4, "lr": 1e-2})


def test_nearest_action_rounds_to_the_action_angles():
    # ACTION_ANGLES = (-1.4, -0.7, 0.0, 0.7, 1.4)
    angles = np.array([-3.0, -1.1, -0.9, 0.2, 0.5, 1.2, 9.0])
    assert nearest_action(angles).tolist() == [0, 0, 1, 2, 3, 4, 4]


def test_open_loop_gait_targets_by_hand():
    gait = OpenLoopGait(period=4, amplitude=(1.0, 0.5), offset=(0.0, -0.7), phase=(0.0, np.pi / 2))
    # t = 1: sin(pi/2) = 1 and sin(pi) = 0 -> targets (1.0, -0.7) -> indices (3 or 4: 1.0 is nearer 0.7), 1
    assert gait.targets(1) == pytest.approx([1.0, -0.7])
    assert gait.indices(1).tolist() == [3, 1]
    # a period later the same
    assert gait.indices(5).tolist() == gait.indices(1).tolist()
    # t = 3: sin(3 pi / 2) = -1, sin(2 pi) = 0
    assert gait.targets(3) == pytest.approx([-1.0, -0.7])


def test_drawn_gaits_stay_in_their_ranges_and_repeat_with_the_seed():
    config = load_pretrain_config(None, WARM)
    a = draw_gaits(config.warm_start, 4, 20, np.random.default_rng(3))
    b = draw_gaits(config.warm_start, 4, 20, np.random.default_rng(3))
    assert a == b
    for gait in a:
        assert gait.period in config.warm_start.periods
        assert all(0.3 <= x <= 1.6 for x in gait.amplitude) and all(-1.0 <= x <= 1.0 for x in gait.offset)
    # the warm start's streams are apart from each other and from the validation seeds
    from eco.run.pretrain import validation_seeds
    seeds = warm_start_seeds(0)
    assert len(set(seeds)) == 3 and not set(seeds) & set(validation_seeds(0, 8))


def test_a_still_gait_scores_the_standing_reward_in_closed_form():
    """Amplitude 0, offset 0: every target is the rest pose, the body stands, so Eq. 10 over T steps is
    (w_stand + w_height) T with no move (|COM| ~ 0) and no action change."""
    from eco.morph import compile_robot, demo_design

    config = load_pretrain_config(None, WARM)
    spec = compile_robot(demo_design(config.demo, config.grid), voxel_size=config.voxel_size)
    joints = int(spec.joint_count)
    still = OpenLoopGait(4, (0.0,) * joints, (0.0,) * joints, (0.0,) * joints)
    swing = OpenLoopGait(4, (1.4,) * joints, (0.0,) * joints, (0.0,) * joints)
    steps = 5
    [rest, moving] = score_gaits(spec, [still, swing], config, steps)
    w = config.reward
    assert rest["upright_fraction"] == 1.0 and not rest["frozen"]
    assert rest["terms"]["act"] == 0.0
    assert rest["terms"]["stand"] == pytest.approx(w.stand * steps)
    assert rest["terms"]["height"] == pytest.approx(w.height * steps)
    assert abs(rest["com_forward"]) < 1e-3
    assert rest["episode_return"] == pytest.approx(sum(rest["terms"].values()))
    # the swinging gait changes its targets: sin at t = 0..4 of period 4 is 0, 1, 0, -1, 0 -> angles
    # 0, 1.4, 0, -1.4, 0 per joint: changes 1.4^2 four times per joint
    assert moving["terms"]["act"] == pytest.approx(-w.act * joints * 4 * 1.4**2, rel=1e-6)


def test_search_prefers_upright_gaits_and_is_deterministic():
    config = load_pretrain_config(None, WARM)
    from eco.morph import compile_robot, demo_design

    spec = compile_robot(demo_design(config.demo, config.grid), voxel_size=config.voxel_size)
    gait, summary = search_gait(spec, config)
    again, summary2 = search_gait(spec, config)
    assert gait == again and summary["score"] == summary2["score"]
    assert summary["candidates"] == 4 and summary["gait"] == gait.to_dict()
    # the winner's score is what scoring it alone gives (independent copies of one body)
    steps = summary["steps"]
    [alone] = score_gaits(spec, [gait], config, steps)
    assert alone["episode_return"] == pytest.approx(summary["score"]["episode_return"], rel=1e-9, abs=1e-9)


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    out = tmp_path_factory.mktemp("warm") / "run"
    run = Pretraining.start(load_pretrain_config(None, WARM), out)
    history = run.run()
    return out, history


@pytest.mark.slow
def test_the_warm_start_imitates_the_gait_and_is_recorded(warm):
    out, history = warm
    record = json.loads((out / "warm_start.json").read_text())
    fit = record["imitation"]
    # over the whole imitation rollout: the cross-entropy to the gait's actions fell, the modes agree more
    assert fit["after"]["cross_entropy"] < fit["before"]["cross_entropy"]
    assert fit["after"]["accuracy"] > fit["before"]["accuracy"]
    assert record["validation"]["episode_return"] is not None
    assert record["search"]["candidates"] == 4
    assert len(history) == 2 and history[0]["iteration"] == 1
    assert read_checkpoint(out / "checkpoints" / "last.pt")["warm_started"] is True
    sidecar = json.loads((out / "expert.json").read_text())
    assert sidecar["config"]["warm_start"]["candidates"] == 4


@pytest.mark.slow
def test_a_run_resumed_after_its_warm_start_does_not_repeat_it_and_matches(warm, tmp_path):
    out, history = warm
    part = tmp_path / "part"
    run = Pretraining.start(load_pretrain_config(None, WARM), part)
    run.warm_start()
    run.dir.release()
    first = (part / "warm_start.json").read_bytes()
    resumed = Pretraining.resume(part)
    assert resumed.warm_started and resumed.iteration == 0
    resumed_history = resumed.run()
    assert (part / "warm_start.json").read_bytes() == first  # not rewritten
    assert scientific(resumed_history) == scientific(history)
    expected, got = expert_tensors(out / "expert.pt"), expert_tensors(part / "expert.pt")
    assert all(np.array_equal(expected[k].numpy(), got[k].numpy()) for k in expected)


def test_the_warm_start_is_off_by_default():
    assert load_pretrain_config(None, TINY).warm_start.candidates == 0
    with pytest.raises(Exception, match="warm_start.noise"):
        load_pretrain_config(None, dict(TINY, warm_start={"noise": 2.0}))
