"""The compact large-grid VAE, progressive growing (eco.genome.grow) and design reuse with cube
symmetries (eco.genome.pool): shapes, exact weight transfer, invariants, bit-identical resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from eco.config import ConfigError
from eco.genome import VAE, CheckpointError, VAEConfig, load_vae, shipped_checkpoint
from eco.genome.config import GenomeConfig, TrainConfig
from eco.genome.grow import grow_into, grown_state
from eco.genome.model import ResBlock3d
from eco.genome.pool import SYMMETRIES, ReusePool, numpy_symmetry, symmetry_maps
from eco.genome.train import Trainer
from eco.morph import compile_robot, generate_body_plans

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]

COMPACT64 = VAEConfig(grid=64, channels=(8, 12, 16, 32, 64), levels=4, top_blocks=0, coordinates=True)  # grown from grid32-grow


def test_compact_widths_and_full_resolution_blocks():
    assert COMPACT64.widths == [8, 12, 16, 32, 64]
    assert VAEConfig(grid=32, width=8, levels=3).widths == [8, 16, 32, 64]  # no channels: the doubling rule
    assert COMPACT64.full_res_blocks == 0 and VAEConfig().full_res_blocks == 1
    vae = VAE(COMPACT64)
    # residual blocks: encoder levels 1..3 and the bottleneck, decoder levels 4..1; none at 64^3
    assert sum(isinstance(m, ResBlock3d) for m in vae.down) == 4
    assert sum(isinstance(m, ResBlock3d) for m in vae.up) == 4
    assert isinstance(vae.down[0], torch.nn.GroupNorm) and vae.down[2].stride == (2, 2, 2)  # stem -> norm, SiLU, stride-2 conv
    assert vae.stem.in_channels == 13 and vae.stem.out_channels == 8
    assert vae.up[-1].in_channels == 8 and vae.up[-1].out_channels == 10
    size_mb = (sum(p.numel() for p in vae.parameters()) * 2 + 4 * 512 * 514) / 1e6  # fp16 weights + fp32 latent stats
    assert size_mb < 20


def test_compact_forward_shapes():
    # the same layout one grid smaller (2^3 bottleneck) keeps the test fast
    config = VAEConfig(grid=32, latent_size=16, channels=(8, 12, 16, 32, 64), levels=4, top_blocks=0, groups=2)
    vae = VAE(config)
    labels = torch.from_numpy(generate_body_plans(2, 32, seed=1))
    logits, mean, logvar = vae(labels, generator=torch.Generator().manual_seed(0))
    assert logits.shape == (2, 10, 32, 32, 32) and mean.shape == logvar.shape == (2, 16)
    assert vae.decode(np.zeros((3, 16), np.float32)).shape == (3, 32, 32, 32)


def test_bad_channels_or_top_blocks_is_a_config_error():
    with pytest.raises(ConfigError, match=r"model.channels = \[8, 16\] must hold levels \+ 1 = 3"):
        VAEConfig(levels=2, channels=(8, 16))
    with pytest.raises(ConfigError, match="top_blocks"):
        VAEConfig(top_blocks=-2)


def _grown_pair():
    small = load_vae(shipped_checkpoint(16))
    big = VAE(VAEConfig(grid=32, channels=(12, 16, 32, 64), levels=3, coordinates=True))
    copied = grow_into(big, small.state_dict(), small.config)
    return small, big, copied


def test_growing_the_shipped_16_model_copies_its_inner_network_exactly():
    small, big, copied = _grown_pair()
    new = sum(p.numel() for name, p in big.named_parameters() if name.startswith("stem."))
    assert copied > 0.95 * sum(v.numel() for v in big.state_dict().values()) and new > 0
    torch.manual_seed(0)
    with torch.no_grad():
        # the encoder from 16^3 features on: the small model's whole encoder after its stem
        h = torch.randn(2, 16, 16, 16, 16)
        shift = big.config.full_res_blocks + 3
        assert torch.equal(big.down[shift:](h), small.down(h))
        assert torch.equal(big.pool_proj(big.down[shift:](h)), small.pool_proj(small.down(h)))
        # the decoder down to 16^3: the small model's decoder without its output layers
        z = torch.randn(2, 512)
        keep = small.config.levels * (small.config.blocks + 3) + small.config.full_res_blocks
        b = big.config.bottleneck
        x_big = big.expand(z).view(2, 64, b, b, b)
        x_small = small.expand(z).view(2, 64, b, b, b)
        assert torch.equal(big.up[:keep](x_big), small.up[:keep](x_small))
    for name in ("latent_mean", "latent_std", "latent_basis"):
        assert torch.equal(getattr(big, name), getattr(small, name)), name


def test_growing_leaves_the_smaller_models_calibrated_thresholds_behind():
    # logit_bias holds thresholds calibrated on the small model's own decodes (the shipped 32^3 model:
    # 0.6 on the empty class); the grown model has a new output layer, so it starts from zero
    small = load_vae(shipped_checkpoint(16))
    small.logit_bias[0] = 0.6
    big = VAE(VAEConfig(grid=32, channels=(12, 16, 32, 64), levels=3, coordinates=True))
    grow_into(big, small.state_dict(), small.config)
    assert "logit_bias" not in grown_state(small.state_dict(), small.config, big.config)
    assert torch.equal(big.logit_bias, torch.zeros_like(big.logit_bias))


def test_growing_refuses_a_model_whose_inner_channels_differ():
    small = load_vae(shipped_checkpoint(16))
    with pytest.raises(CheckpointError, match=r"set model.channels=\[C, 16, 32, 64\]"):
        grown_state(small.state_dict(), small.config, VAEConfig(grid=32, width=12, levels=3))
    with pytest.raises(CheckpointError, match="model.grid must be 32"):
        grown_state(small.state_dict(), small.config, VAEConfig(grid=64, width=8, levels=3))


def test_symmetry_maps_are_the_48_distinct_cube_symmetries():
    grid = 4
    maps = symmetry_maps(grid)
    assert maps.shape == (48, 64) and len(SYMMETRIES) == 48
    assert torch.equal(maps[0], torch.arange(64))
    assert all(torch.equal(torch.sort(m).values, torch.arange(64)) for m in maps)  # permutations
    design = np.random.default_rng(0).integers(0, 10, (grid, grid, grid)).astype(np.uint8)
    flat = torch.from_numpy(design).reshape(1, -1)
    images = {flat.gather(1, maps[s : s + 1]).numpy().tobytes() for s in range(48)}
    assert len(images) == 48  # a generic cube has 48 distinct images
    for s in (1, 7, 13, 47):
        assert np.array_equal(flat.gather(1, maps[s : s + 1]).view(grid, grid, grid).numpy(), numpy_symmetry(design, s))


def test_cube_symmetries_keep_validity_and_label_counts():
    # the augmentation's premise: the compiler's checks are geometric
    designs = generate_body_plans(6, 16, seed=3)
    for i, design in enumerate(designs):
        valid = bool(compile_robot(design))
        for s in (5, 22, 41):
            moved = numpy_symmetry(design, s)
            assert np.array_equal(np.bincount(moved.ravel(), minlength=10), np.bincount(design.ravel(), minlength=10))
            assert bool(compile_robot(moved)) == valid, (i, s)


def test_reuse_pool_mixes_fresh_and_ring_designs_deterministically():
    grid = 8
    pool = ReusePool(grid, batch_size=8, capacity=6, seed=0, augment=False)
    batches = [torch.full((2, grid, grid, grid), k, dtype=torch.uint8) for k in range(5)]  # design value = its fresh batch
    out = [pool.batch(b, step) for step, b in enumerate(batches)]
    for step, labels in enumerate(out):
        values = labels[:, 0, 0, 0].tolist()
        assert values[:2] == [step, step]  # the fresh designs first
        oldest = max(0, step - 2)  # the ring holds the last 6 designs = 3 batches
        assert all(oldest <= v <= step for v in values[2:]), (step, values)
    assert pool.filled == 6 and pool.added == 10
    again = ReusePool(grid, batch_size=8, capacity=6, seed=0, augment=False)
    assert all(torch.equal(again.batch(b, step), o) for step, (b, o) in enumerate(zip(batches, out)))


def test_reuse_pool_augments_each_design_by_a_symmetry():
    grid = 4
    design = torch.from_numpy(np.random.default_rng(1).integers(0, 10, (1, grid, grid, grid)).astype(np.uint8))
    pool = ReusePool(grid, batch_size=16, capacity=4, seed=0, augment=True)
    labels = pool.batch(design, step=0).numpy()
    images = {numpy_symmetry(design[0].numpy(), s).tobytes(): s for s in range(48)}
    assert all(d.tobytes() in images for d in labels)
    assert len({d.tobytes() for d in labels}) > 4  # 16 independent draws of 48 symmetries


def _pool_config(steps: int) -> GenomeConfig:
    model = VAEConfig(grid=16, latent_size=8, channels=(4, 6, 8), levels=2, top_blocks=0, groups=2)
    train = TrainConfig(
        steps=steps, batch_size=4, reuse=2, pool_size=6, augment=True, valid_only=False, warmup_steps=2, eval_every=1000,
        eval_count=4, checkpoint_every=1000, stats_count=8, beta=0.1, beta_warmup_steps=2,
    )
    return GenomeConfig(model=model, train=train)


def test_resume_with_reuse_pool_and_compact_model_is_bit_identical(tmp_path):
    config = _pool_config(steps=8)
    Trainer(config, tmp_path / "straight", log=lambda *_: None).run()
    first = Trainer(config, tmp_path / "resumed", log=lambda *_: None)
    first.run(max_minutes=0.0)  # one step, then a checkpoint
    assert first.step == 1
    Trainer(config, tmp_path / "resumed", resume=True, log=lambda *_: None).run(max_minutes=0.0)  # step 2 (the pool rebuilt)
    third = Trainer(config, tmp_path / "resumed", resume=True, log=lambda *_: None)
    assert third.step == 2
    third.run()
    a = load_vae(tmp_path / "straight" / "checkpoint.pt")
    b = load_vae(tmp_path / "resumed" / "checkpoint.pt")
    assert a.step == b.step == 8
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), name


def test_reuse_must_divide_the_batch():
    with pytest.raises(ConfigError, match="train.reuse = 3 must be >= 1 and divide train.batch_size = 8"):
        TrainConfig(batch_size=8, reuse=3)


def test_small_valid_only_batches_draw_small_chunks_and_large_ones_are_unchanged():
    from eco.genome.data import VALID_CHUNK, SyntheticBatches, step_seed, valid_body_plans

    seed = step_seed(3, 0)
    small = SyntheticBatches(16, 4, 3, valid_only=True)[0].numpy()
    assert np.array_equal(small, valid_body_plans(4, 16, seed, chunk=4))
    assert all(compile_robot(d) for d in small)  # a batch of 4 compiles chunks of 4 designs, not 32
    # batch sizes >= VALID_CHUNK keep the chunk of every earlier run (e.g. the shipped vg16's 256)
    large = SyntheticBatches(16, VALID_CHUNK, 3, valid_only=True)[0].numpy()
    assert np.array_equal(large, valid_body_plans(VALID_CHUNK, 16, seed))


def test_trainer_grow_starts_from_the_smaller_model_and_the_32_recipe_grows_into_the_64_one(tmp_path):
    from eco.genome.checkpoint import save_checkpoint, training_payload
    from eco.genome.config import load_genome_config

    small_config = GenomeConfig(model=VAEConfig(grid=8, latent_size=8, channels=(4, 6), levels=1, groups=2), train=TrainConfig())
    torch.manual_seed(3)
    small = VAE(small_config.model)
    save_checkpoint(tmp_path / "small.pt", training_payload(small, small_config, 7, {}, half=True))
    big_model = VAEConfig(grid=16, latent_size=8, channels=(3, 4, 6), levels=2, groups=2)
    config = GenomeConfig(model=big_model, train=_pool_config(steps=2).train)
    trainer = Trainer(config, tmp_path / "grown", grow=tmp_path / "small.pt", log=lambda *_: None)
    shift = big_model.full_res_blocks + 3
    for name, value in small.down.state_dict().items():
        index, rest = name.split(".", 1)
        assert torch.equal(trainer.vae.down.state_dict()[f"{int(index) + shift}.{rest}"], value.half().float()), name
    assert torch.equal(trainer.vae.expand.weight, small.expand.weight.half().float())
    trainer.run()
    assert load_vae(tmp_path / "grown" / "checkpoint.pt").step == 2
    # the shipped recipes chain: 16^3 shipped -> grid32-grow -> grid64-grow
    g32 = load_genome_config(ROOT / "configs/vae/grid32-grow.yaml").model
    g64 = load_genome_config(ROOT / "configs/vae/grid64-grow.yaml").model
    assert g32.widths[1:] == load_vae(shipped_checkpoint(16)).config.widths
    assert g64.widths[1:] == g32.widths and g64.full_res_blocks == 0
    grown_state(VAE(g32).state_dict(), g32, g64)  # no error: the 64^3 recipe grows from the 32^3 one
