"""Throughput of VAE training, split into its two costs: making designs and the model step.

    eco bench vae --config configs/vae/grid32.yaml --device cuda [--seconds 20]

Prints JSON: ``generate_designs_per_s_per_core`` (the synthetic generator on one core; valid
designs only with ``train.valid_only``), ``model_designs_per_s`` (forward + backward + AdamW on a
fixed batch, no data cost; bf16 autocast on CUDA unless ``--precision fp32``,
``train.channels_last`` as configured, ``torch.compile`` with ``--compile``) and the implied
``cores_to_feed_model``. ``--data-only --workers W`` instead times the training stream itself
(``batch_stream`` with W worker processes, the trainer's data path): ``stream_designs_per_s``.
Timing only: nothing here is asserted in tests.
"""

from __future__ import annotations

import json
import time

import torch

from eco import cli
from eco.genome.config import load_genome_config
from eco.genome.data import SyntheticBatches, batch_stream
from eco.genome.loss import vae_loss
from eco.genome.model import VAE, training_forward


def bench(config, device: str = "cpu", seconds: float = 20.0, precision: str = "bf16", compile: bool = False) -> dict:
    """Measure generator and model throughput for ``config`` (GenomeConfig) on ``device``.

    ``precision``: ``bf16`` autocasts the forward pass on CUDA (the trainer's setting; on the CPU it
    runs fp32 either way), ``fp32`` never does. ``compile`` (or ``train.compile``): the encoder and
    decoder run ``torch.compile``d as in the trainer (``training_forward``; the compilation happens
    in the warm-up, outside the timing)."""
    if precision not in ("bf16", "fp32"):
        raise ValueError(f"precision must be bf16 or fp32, got {precision!r}")
    t, m = config.train, config.model
    compile = compile or t.compile
    data = SyntheticBatches(m.grid, t.batch_size, t.seed, valid_only=t.valid_only)
    start, batches = time.perf_counter(), []
    while time.perf_counter() - start < seconds / 4 or not batches:
        batches.append(data[len(batches)])
    gen_rate = len(batches) * t.batch_size / (time.perf_counter() - start)
    dev = torch.device(device)
    torch.backends.cudnn.benchmark = True
    torch.manual_seed(0)
    vae = VAE(m).to(dev)
    if t.channels_last:
        vae = vae.to(memory_format=torch.channels_last_3d)
    opt = torch.optim.AdamW(vae.parameters(), lr=t.lr)
    labels = batches[0].to(dev)
    amp = precision == "bf16" and dev.type == "cuda"
    # the trainer's path: eps from a seeded generator, encoder and decoder compiled with ``compile``
    forward, noise = training_forward(vae, compile), torch.Generator(device=dev)

    def step():
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
            logits, mean, logvar = forward(labels, generator=noise)
        loss = vae_loss(logits.float(), labels, mean.float(), logvar.float(), t.beta)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(3):  # warm-up (cudnn autotune, allocator, the compilation)
        step()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    start, steps = time.perf_counter(), 0
    while time.perf_counter() - start < 3 * seconds / 4 or steps < 3:
        step()
        steps += 1
        if dev.type == "cuda" and steps % 10 == 0:
            torch.cuda.synchronize()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    model_rate = steps * t.batch_size / (time.perf_counter() - start)
    return {
        "grid": m.grid,
        "channels": m.widths,
        "batch_size": t.batch_size,
        "channels_last": t.channels_last,
        "precision": "bf16" if amp else "fp32",
        "compiled": compile,
        "valid_only": t.valid_only,
        "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else f"cpu ({torch.get_num_threads()} threads)",
        "parameters": sum(p.numel() for p in vae.parameters()),
        "generate_designs_per_s_per_core": gen_rate,
        "model_designs_per_s": model_rate,
        "cores_to_feed_model": model_rate / gen_rate,
    }


def stream_rate(config, workers: int, seconds: float = 20.0, batch_size: int = 16) -> dict:
    """Designs/s of the training stream (``batch_stream``, ``workers`` processes, batches of
    ``batch_size``), timed from the first batch's arrival (worker start-up excluded) for ``seconds``."""
    t, m = config.train, config.model
    stream = batch_stream(m.grid, batch_size, t.seed, 0, 10**9, workers, t.permute_bones, t.valid_only)
    next(stream)
    start, count = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        count += len(next(stream))
    rate = count / (time.perf_counter() - start)
    del stream
    return {"grid": m.grid, "workers": workers, "valid_only": t.valid_only, "stream_batch_size": batch_size, "stream_designs_per_s": rate}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser("bench vae", __doc__.split("\n\n")[0])
    parser.add_argument("--config")
    parser.add_argument("--device", default="cpu", type=cli.device, metavar="cpu|cuda|cuda:N")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--data-only", action="store_true", help="time the training stream only (see --workers)")
    parser.add_argument("--workers", type=int, default=None, help="with --data-only: worker processes (default train.data_workers)")
    parser.add_argument("--precision", choices=("bf16", "fp32"), default="bf16", help="bf16 autocast on CUDA (the trainer's) or fp32")
    parser.add_argument("--compile", action="store_true", help="time the model step under torch.compile")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    from eco.config import parse_overrides

    config = load_genome_config(args.config, parse_overrides(args.set))
    if args.data_only:
        workers = config.train.data_workers if args.workers is None else args.workers
        print(json.dumps(stream_rate(config, workers, args.seconds), indent=1))
    else:
        print(json.dumps(bench(config, args.device, args.seconds, args.precision, args.compile), indent=1))
    return 0
