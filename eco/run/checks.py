"""Feasibility checks of a run config: values each within their field's rules (declared on the
fields, ``eco.config.check_config``) that together make a run impossible, refused with a
``ConfigError`` that gives the estimate.

``check_memory(config)`` refuses a population or an episode whose rollout storage cannot fit the
machine; ``check_feasible(config)`` refuses more elites than samples and a substep below
``MIN_SUBSTEP``.
"""

from __future__ import annotations

import os
from typing import Any

from eco.config import ConfigError

#: Shortest substep a run accepts [s]. The explicit integrator's stable substep (``SimConfig.stable_dt``)
#: falls as 1 / sqrt(Young's modulus / density) x voxel size: at the defaults it is ~2 ms at 4 cm
#: voxels and ~0.5 ms at 1 cm; below 1e-5 s a 10 Hz control period takes over 10,000 substeps (a
#: 10 s episode over a million per robot), and the build and capture of one control period grow
#: with it without bound (``sim.youngs_modulus=1e15`` hung there).
MIN_SUBSTEP = 1e-5


def check_feasible(config: Any) -> None:
    """Refuse values that make a run impossible, with the estimate that makes them so:
    ``evo.elite_count`` above ``evo.population_size``, and a substep (``sim.dt``, or the stable
    substep the stiffness, densities, voxel size and ``sim.dt_safety`` give) below ``MIN_SUBSTEP``.
    ``config`` must have its voxel size resolved (``finalize`` calls this)."""
    evo = config.evo
    if evo.elite_count > evo.population_size:
        raise ConfigError(
            f"evo.elite_count = {evo.elite_count} is more than evo.population_size = {evo.population_size}: the elites "
            f"are the best designs kept from one generation to the next, re-evaluated beside its {evo.population_size} "
            "new samples, and cannot outnumber them; set evo.elite_count to at most evo.population_size"
        )
    check_substep(config)


def check_substep(config: Any) -> None:
    """Refuse a substep below ``MIN_SUBSTEP`` (``check_feasible``); ``config`` is any config with a
    ``sim`` (its voxel size resolved), ``episode_seconds`` and ``control_steps`` (a run's or a
    pretraining's)."""
    sim = config.sim
    dt = sim.dt if sim.dt is not None else sim.stable_dt()
    if not dt >= MIN_SUBSTEP:
        per_period = sim.control_period / dt
        per_episode = per_period * config.control_steps
        if sim.dt is not None:
            cause = f"sim.dt = {sim.dt:.3g} s"
            fix = "raise sim.dt, or leave it unset (the stable substep of the material)"
        else:
            fix = "lower sim.youngs_modulus (the default is 3e4 Pa) or raise the voxel size"
            cause = (f"sim.youngs_modulus = {sim.youngs_modulus:.3g} Pa (soft density {sim.soft_density:.3g}, bone "
                     f"density {sim.bone_density:.3g} kg/m^3, voxel size {sim.voxel_size:.3g} m, contact stiffness "
                     f"factor {sim.contact_stiffness_factor:.3g}, dt_safety {sim.dt_safety:.3g}) gives a stable substep "
                     f"of {dt:.3g} s")
        raise ConfigError(
            f"{cause}, below the shortest substep a run accepts ({MIN_SUBSTEP:g} s): a control period at "
            f"{sim.control_hz:g} Hz would take about {per_period:.3g} substeps and an episode of "
            f"{config.episode_seconds:g} s about {per_episode:.3g} per robot; {fix}"
        )


#: Bytes one sampled voxel adds to the rollout storage per control step: robot and bone index
#: (int64 each) + position and velocity (3 float32 each) + strain (1 float32) = 8 + 8 + 12 + 12 + 4.
VOXEL_STEP_BYTES = 44


def memory_limit(device: str) -> tuple[int, str]:
    """Bytes of memory the rollout storage lives in, and which: the GPU's total memory on a CUDA
    device that torch sees, else the machine's physical memory."""
    if device.startswith("cuda"):
        try:
            import torch

            if torch.cuda.is_available():
                index = int(device.split(":")[1]) if ":" in device else 0
                if index < torch.cuda.device_count():
                    return int(torch.cuda.get_device_properties(index).total_memory), f"the memory of {device}"
        except Exception:  # noqa: BLE001 (no usable CUDA: the device check refuses it later)
            pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")), "this machine's memory"


def rollout_bytes(config: Any) -> int:
    """Estimate [bytes] of one generation's rollout storage: (population + elites) robots x
    control steps x sampled voxels per robot (``voxel_samples``, at most grid^3) x
    ``VOXEL_STEP_BYTES``. Bones, joints and the simulation itself come on top."""
    robots = config.evo.population_size + config.evo.elite_count
    voxels = min(config.voxel_samples, config.grid**3)
    return robots * config.control_steps * voxels * VOXEL_STEP_BYTES


def check_memory(config: Any) -> None:
    """Refuse a config whose rollout storage (``rollout_bytes``) exceeds the memory it lives in."""
    need = rollout_bytes(config)
    have, which = memory_limit(config.device)
    if need > have:
        robots = config.evo.population_size + config.evo.elite_count
        raise ConfigError(
            f"evo.population_size = {config.evo.population_size}, episode_seconds = {config.episode_seconds}: "
            f"one generation's rollout storage needs about {need / 2**30:.3g} GiB ({robots} robots x "
            f"{config.control_steps} control steps x {min(config.voxel_samples, config.grid**3)} voxels x "
            f"{VOXEL_STEP_BYTES} bytes) but {which} is {have / 2**30:.3g} GiB; lower evo.population_size, "
            "episode_seconds or voxel_samples"
        )
