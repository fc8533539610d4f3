"""Coarse VAEs (``model.resample``), the logit bias and its calibration (``eco.genome.calibrate``)."""

import dataclasses

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from eco.config import ConfigError
from eco.genome.config import GenomeConfig, TrainConfig, VAEConfig
from eco.genome.model import VAE

torch.set_num_threads(1)
SMALL = VAEConfig(grid=8, latent_size=8, channels=(4, 8), levels=1, pool_channels=8, coordinates=True)
COARSE = dataclasses.replace(SMALL, grid=16, resample=2)


def _pair(seed: int = 0) -> tuple[VAE, VAE]:
    torch.manual_seed(seed)
    small = VAE(SMALL).eval()
    coarse = VAE(COARSE).eval()
    coarse.load_state_dict(small.state_dict())  # same network: the same parameters and buffers
    return small, coarse


def test_resample_configs_are_checked_and_share_the_network():
    assert COARSE.network_grid == 8 and COARSE.bottleneck == 4 and COARSE.network() == SMALL
    with pytest.raises(ConfigError, match="model.resample = 0 must be at least 1"):
        VAEConfig(grid=16, resample=0)
    with pytest.raises(ConfigError, match="divisible by model.resample = 3"):
        VAEConfig(grid=16, resample=3, levels=1)
    with pytest.raises(ConfigError, match=r"network grid \(grid / resample = 8\) and divisible by 2\*\*levels = 16"):
        VAEConfig(grid=16, resample=2, levels=4)
    with pytest.raises(ConfigError, match="must be >= 8 and divisible by 2"):
        VAEConfig(grid=12, levels=3)


def test_pooling_takes_each_blocks_most_frequent_label_and_the_lower_on_a_tie():
    _, coarse = _pair()
    labels = torch.zeros(1, 16, 16, 16, dtype=torch.long)
    labels[0, 0:2, 0:2, 0:2] = 3  # a whole block of bone 3
    labels[0, 2, 0, 0] = 1  # one soft voxel of 8: empty wins
    labels[0, 4:6, 0:2, 0] = 1  # 4 soft, 4 empty: the tie goes to empty (0)
    labels[0, 6:8, 0:2, 0:2] = 1
    labels[0, 6, 0, 0] = labels[0, 6, 0, 1] = labels[0, 6, 1, 0] = 2  # 5 soft, 3 bone 2: soft
    pooled = coarse.pooled(labels)[0]
    assert pooled.shape == (8, 8, 8)
    assert pooled[0, 0, 0] == 3 and pooled[1, 0, 0] == 0 and pooled[2, 0, 0] == 0 and pooled[3, 0, 0] == 1
    assert int(pooled.sum()) == 3 + 1


def test_a_coarse_model_encodes_an_upsampled_design_as_its_network_encodes_the_design():
    small, coarse = _pair()
    rng = np.random.default_rng(0)
    design = rng.integers(0, 10, size=(3, 8, 8, 8)).astype(np.uint8)
    upsampled = design.repeat(2, 1).repeat(2, 2).repeat(2, 3)
    np.testing.assert_array_equal(coarse.encode(upsampled)[0], small.encode(design)[0])


def test_a_coarse_model_decodes_the_trilinear_upsampling_of_its_networks_logits_plus_the_bias():
    small, coarse = _pair()
    z = torch.randn(2, 8)
    with torch.no_grad():
        expected = F.interpolate(small.decode_logits(z), scale_factor=2, mode="trilinear", align_corners=False)
        np.testing.assert_allclose(coarse.decode_logits(z).numpy(), expected.numpy(), rtol=1e-6, atol=1e-6)
        coarse.logit_bias[0] = 1e6  # every voxel empty
        assert coarse.decode(z.numpy()).shape == (2, 16, 16, 16) and not coarse.decode(z.numpy()).any()
        coarse.logit_bias.zero_()
        coarse.logit_bias[4] = 1e6  # every voxel bone label 4
        assert (coarse.decode(z.numpy()) == 4).all()


def test_trilinear_upsampling_keeps_a_constant_logit_field():
    _, coarse = _pair()
    with torch.no_grad():
        for p in coarse.up[-1].parameters():  # the output 1x1 conv: weight 0, bias per class
            p.zero_()
        coarse.up[-1].bias.copy_(torch.arange(10.0))
        logits = coarse.decode_logits(torch.randn(1, 8))
    np.testing.assert_allclose(logits[0, :, 3, 5, 7].numpy(), np.arange(10.0), atol=1e-5)


def test_a_checkpoint_without_a_logit_bias_loads_with_a_zero_one(tmp_path):
    from eco.config import to_dict
    from eco.genome.checkpoint import load_vae, save_checkpoint, training_payload

    small, _ = _pair()
    payload = training_payload(small, GenomeConfig(model=SMALL), 5, {})
    payload["state_dict"].pop("logit_bias")
    save_checkpoint(tmp_path / "old.pt", payload)
    loaded = load_vae(tmp_path / "old.pt")
    assert torch.equal(loaded.logit_bias, torch.zeros(10)) and loaded.step == 5
    # a bias survives a half-precision round trip in full precision
    with torch.no_grad():
        small.logit_bias[0] = -0.3
    save_checkpoint(tmp_path / "new.pt", training_payload(small, GenomeConfig(model=SMALL), 5, {}, half=True))
    assert load_vae(tmp_path / "new.pt").logit_bias[0].item() == pytest.approx(-0.3, abs=1e-7)
    assert to_dict(load_vae(tmp_path / "new.pt").genome_config.model) == to_dict(SMALL)


def test_the_offset_grid_counts_match_a_direct_argmax():
    from eco.genome.calibrate import occupied_iou_by_offset
    from eco.genome.metrics import reconstruction_metrics

    _, coarse = _pair(3)
    coarse.genome_config = GenomeConfig(model=COARSE)
    designs = np.random.default_rng(1).integers(0, 3, size=(4, 16, 16, 16)).astype(np.uint8)
    by_offset = occupied_iou_by_offset(coarse, designs, offsets=(-0.5, 0.0, 0.4), batch_size=3)
    mean, _ = coarse.encode(designs)
    for offset, iou in by_offset.items():
        with torch.no_grad():
            coarse.logit_bias.zero_()
            coarse.logit_bias[0] = offset
        decoded = coarse.decode(mean)
        assert iou == pytest.approx(reconstruction_metrics(designs, decoded)["occupied_iou"], abs=1e-12), offset


def test_calibration_picks_the_best_offset_on_its_own_designs_and_sets_only_the_empty_bias():
    from eco.genome.calibrate import CALIBRATION_SEED_OFFSET, calibrate_empty_offset, calibration_designs

    _, coarse = _pair(4)
    coarse.genome_config = GenomeConfig(model=COARSE, train=TrainConfig(heldout_seed=11))
    with torch.no_grad():
        coarse.logit_bias[5] = 2.0  # replaced: calibration measures without the old bias
    record = calibrate_empty_offset(coarse, 3, offsets=(-1.0, 0.0, 1.0))
    assert record["seed"] == 11 + CALIBRATION_SEED_OFFSET and record["count"] == 3
    best = max(record["occupied_iou_by_offset"].values())
    assert record["occupied_iou_calibrated"] == best == record["occupied_iou_by_offset"][record["empty_offset"]]
    assert coarse.logit_bias[0].item() == record["empty_offset"] and not coarse.logit_bias[1:].any()
    from eco.morph import generate_body_plans

    np.testing.assert_array_equal(calibration_designs(coarse, 2), generate_body_plans(2, 16, 11 + CALIBRATION_SEED_OFFSET))
    with pytest.raises(ValueError, match="at least 1 design"):
        calibrate_empty_offset(coarse, 0)


def test_a_coarse_run_starts_from_a_model_of_its_network_and_zero_steps_save_it(tmp_path):
    from eco.genome.checkpoint import load_vae
    from eco.genome.train import Trainer

    train = TrainConfig(steps=3, batch_size=4, warmup_steps=1, beta_warmup_steps=0, eval_every=10**9,
                        checkpoint_every=10**9, eval_count=8, stats_count=8)
    Trainer(GenomeConfig(model=SMALL, train=train), tmp_path / "small", log=lambda *_: None).run()
    small = load_vae(tmp_path / "small" / "checkpoint.pt")
    coarse_config = GenomeConfig(model=COARSE, train=dataclasses.replace(train, steps=0, seed=1))
    lines = []
    trainer = Trainer(coarse_config, tmp_path / "coarse", init=tmp_path / "small" / "checkpoint.pt", log=lines.append)
    assert any("grid-8 model; its network runs this grid-16 model at resample 2" in line for line in lines)
    trainer.run()
    coarse = load_vae(tmp_path / "coarse" / "checkpoint.pt")
    assert coarse.config == COARSE and coarse.step == 0
    weights = coarse.state_dict()
    for name, value in small.state_dict().items():
        if not name.startswith("latent_"):  # the latent stats are measured afresh, on 16^3 designs
            assert torch.equal(value, weights[name]), name
    # the network must be the same; a resumed run must be the very model
    other = GenomeConfig(model=dataclasses.replace(COARSE, channels=(4, 4)), train=coarse_config.train)
    with pytest.raises(ConfigError, match=r"its network \(model config but grid and resample\)"):
        Trainer(other, tmp_path / "other", init=tmp_path / "small" / "checkpoint.pt", log=lambda *_: None)
    with pytest.raises(ConfigError, match="cannot resume"):
        Trainer(GenomeConfig(model=SMALL, train=train), tmp_path / "coarse", resume=True, log=lambda *_: None)


def test_the_thresholds_are_the_best_bone_iou_that_keeps_the_random_valid_fraction_and_occupied_iou():
    from eco.genome.calibrate import choose_thresholds

    def m(bone, valid, occupied=0.92):
        return {"bone_iou": bone, "random_valid": valid, "occupied_iou": occupied}

    # hand-made trade: less bone (b < 0) -> more bone IoU, fewer valid random designs
    bone_only = {(0.0, 0.0): m(0.70, 0.55), (0.0, -0.1): m(0.72, 0.52), (0.0, -0.2): m(0.74, 0.49), (0.0, -0.3): m(0.745, 0.47)}
    assert choose_thresholds(bone_only, 0.5) == (0.0, -0.1)
    assert choose_thresholds(bone_only, 0.52) == (0.0, -0.1)  # the floor itself is kept
    assert choose_thresholds(bone_only, 0.0) == (0.0, -0.3)
    assert choose_thresholds(bone_only, 0.6) is None
    # a tie in bone IoU: the pair nearest (0, 0)
    flat = {(0.0, 0.0): m(0.7, 0.6), (0.0, -0.5): m(0.7, 0.6), (0.4, 0.0): m(0.7, 0.6)}
    assert choose_thresholds(flat, 0.5) == (0.0, 0.0)
    # jointly: a positive empty offset buys back validity for more bone offset, within the occupied floor
    joint = {**bone_only, (0.4, -0.2): m(0.74, 0.51, 0.905), (0.8, -0.3): m(0.745, 0.53, 0.89)}
    assert choose_thresholds(joint, 0.5, 0.9) == (0.4, -0.2)
    assert choose_thresholds(joint, 0.5, 0.0) == (0.8, -0.3)
    assert choose_thresholds(joint, 0.5, 0.95) is None


def test_the_shifted_argmax_is_the_argmax_of_the_shifted_logits_ties_included():
    """Each pair's labels are those of adding e to the empty logit and b to every bone logit, then
    argmax (the first class of the largest logit wins). Integer logits and offsets make ties common:
    between empty and tissue, tissue and bone, two bones, and created by the offsets themselves."""
    from eco.genome.calibrate import shifted_argmax
    from eco.morph.spec import FIRST_BONE

    rng = np.random.default_rng(4)
    pairs = [(e, b) for e in (0.0, 1.0, -1.0) for b in (0.0, -1.0, 2.0, -0.25)]
    for integer, logits in ((True, torch.as_tensor(rng.integers(-2, 3, size=(3, 10, 4, 4, 4))).float()),
                            (False, torch.as_tensor(rng.standard_normal((3, 10, 4, 4, 4))).float())):
        got = shifted_argmax(logits, pairs)
        assert len(got) == len(pairs)
        ties = 0
        for (e, b), labels in zip(pairs, got):
            shifted = logits.clone()
            shifted[:, 0] += e
            shifted[:, FIRST_BONE:] += b
            assert labels.dtype == np.uint8 and labels.shape == (3, 4, 4, 4)
            np.testing.assert_array_equal(labels, shifted.argmax(1).numpy(), err_msg=str((e, b)))
            top = shifted.amax(1, keepdim=True)
            ties += int(((shifted == top).sum(1) > 1).sum())
        assert ties > 0 or not integer  # the integer logits do tie


def test_the_threshold_grid_matches_decoding_with_that_bias(monkeypatch):
    """Each pair's occupied IoU, bone IoU and valid fraction are those of VAE.decode with the pair in
    the bias, random latents taken in genome coordinates (a non-identity basis) as the quality bar
    takes them."""
    from eco.genome import metrics
    from eco.genome.calibrate import threshold_metrics
    from eco.genome.metrics import reconstruction_metrics
    from eco.morph.spec import FIRST_BONE

    small, _ = _pair(5)
    rng = np.random.default_rng(2)
    basis, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    small.set_latent_stats(np.zeros(8), np.ones(8), basis)
    assert not small.identity_basis
    with torch.no_grad():
        small.logit_bias[0] = 0.3  # an empty offset the bone one must keep
    designs = rng.integers(0, 5, size=(5, 8, 8, 8)).astype(np.uint8)
    random_z = rng.standard_normal((6, 8)).astype(np.float32)
    seen = []
    real = metrics.compile_outcomes
    monkeypatch.setattr(metrics, "compile_outcomes", lambda grids: seen.append(grids.copy()) or real(grids))
    pairs = [(e, b) for e in (0.0, 0.7) for b in (0.0, -0.6, -1.5)]
    small.train()
    by_pair = threshold_metrics(small, designs, random_z, (0.0, -0.6, -1.5), (0.0, 0.7), batch_size=4)
    assert small.training  # measured in eval mode, handed back as it came
    small.eval()
    assert list(by_pair) == pairs
    # batches of 4 and 2 random latents, each decoded under every pair in turn
    decoded_grids = {p: np.concatenate([seen[i], seen[len(pairs) + i]]) for i, p in enumerate(pairs)}
    base = small.logit_bias.clone()
    ious = {"occupied_iou": set(), "bone_iou": set()}
    for e, b in pairs:
        with torch.no_grad():
            small.logit_bias.copy_(base)
            small.logit_bias[0] += e
            small.logit_bias[FIRST_BONE:] += b
        np.testing.assert_array_equal(decoded_grids[e, b], small.decode(random_z), err_msg=str((e, b)))
        assert by_pair[e, b]["random_valid"] == metrics.valid_fraction(small.decode(random_z))
        expected = reconstruction_metrics(designs, small.decode(small.encode(designs)[0]))
        for key in ious:
            assert by_pair[e, b][key] == pytest.approx(expected[key], abs=1e-12), (key, e, b)
            ious[key].add(round(expected[key], 9))
    assert len(ious["occupied_iou"]) > 1 and len(ious["bone_iou"]) > 1  # both offsets move this model's sets


def test_bone_calibration_adds_the_chosen_offset_to_the_bone_bias_and_keeps_the_empty_one(monkeypatch):
    from eco.genome import calibrate
    from eco.morph.spec import FIRST_BONE

    small, _ = _pair(6)
    small.genome_config = GenomeConfig(model=SMALL, train=TrainConfig(heldout_seed=11))
    with torch.no_grad():
        small.logit_bias[0] = 0.4
    measured = {(0.0, 0.0): {"occupied_iou": 0.9, "bone_iou": 0.6, "random_valid": 0.7},
                (0.0, -0.25): {"occupied_iou": 0.9, "bone_iou": 0.65, "random_valid": 0.5},
                (0.0, -0.5): {"occupied_iou": 0.9, "bone_iou": 0.7, "random_valid": 0.3},
                (0.3, -0.5): {"occupied_iou": 0.85, "bone_iou": 0.7, "random_valid": 0.5}}
    calls = []

    def fake(vae, designs, random_z, offsets, empty_offsets):
        calls.append((designs, random_z, tuple(offsets), tuple(empty_offsets)))
        return measured

    monkeypatch.setattr(calibrate, "threshold_metrics", fake)
    record = calibrate.calibrate_bone_offset(small, 3, 4, 0.5, min_occupied_iou=0.88)
    assert calls[0][2:] == (calibrate.BONE_OFFSETS, (0.0,))
    assert record["bone_offset"] == -0.25 and record["empty_offset"] == 0.0
    assert record["seed"] == 11 + calibrate.CALIBRATION_SEED_OFFSET and record["min_occupied_iou"] == 0.88
    assert {(r["empty"], r["bone"]) for r in record["grid"]} == set(measured)
    assert small.logit_bias[0].item() == pytest.approx(0.4) and small.logit_bias[1].item() == 0.0
    assert torch.allclose(small.logit_bias[FIRST_BONE:], torch.full_like(small.logit_bias[FIRST_BONE:], -0.25))
    # with the occupied floor lowered, the joint pair wins: both offsets go into the bias
    with torch.no_grad():
        small.logit_bias.zero_()
    record = calibrate.calibrate_bone_offset(small, 3, 4, 0.5, empty_offsets=(0.0, 0.3), min_occupied_iou=0.8)
    assert (record["empty_offset"], record["bone_offset"]) == (0.3, -0.5) and calls[-1][3] == (0.0, 0.3)
    assert small.logit_bias[0].item() == pytest.approx(0.3) and small.logit_bias[1].item() == 0.0
    assert torch.allclose(small.logit_bias[FIRST_BONE:], torch.full_like(small.logit_bias[FIRST_BONE:], -0.5))
    designs, random_z = calls[0][:2]
    # the calibration's own data: designs and latent draws of seed heldout_seed + 2, never the bar's seed 0
    np.testing.assert_array_equal(designs, calibrate.calibration_designs(small, 3))
    from eco.genome.metrics import random_latents

    np.testing.assert_array_equal(random_z, random_latents(small, 4, 13))
    assert not np.array_equal(random_z, random_latents(small, 4, 0))
    # no offset keeps the fraction: the bias stays as it was, and the record says so
    before = small.logit_bias.clone()
    record = calibrate.calibrate_bone_offset(small, 3, 4, 0.9)
    assert record["bone_offset"] is None and record["empty_offset"] is None and torch.equal(small.logit_bias, before)
    with pytest.raises(ValueError, match="at least 1 design and 1 random latent"):
        calibrate.calibrate_bone_offset(small, 3, 0, 0.5)
    with pytest.raises(ValueError, match=r"valid fraction to keep must lie in \[0, 1\]"):
        calibrate.calibrate_bone_offset(small, 3, 4, 1.5)
    with pytest.raises(ValueError, match=r"occupied IoU to keep must lie in \[0, 1\]"):
        calibrate.calibrate_bone_offset(small, 3, 4, 0.5, min_occupied_iou=-0.1)
