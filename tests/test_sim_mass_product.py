"""The block-diagonal P = M J of Featherstone's mass matrix (``kernels/articulation.py``) against
Newton's dense product: the same P and, over a rollout, the same trajectory, bit for bit."""

import numpy as np
import torch
import warp as wp

from eco.kernels import articulation
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import synthetic_robots


def _rollout(sim, actions):
    sim.reset()
    out = []
    for a in actions:
        sim.step(torch.as_tensor(a))
        out.append((sim.obs.voxel_position.clone(), sim.obs.bone_pose.clone(), sim.obs.joint_angle.clone()))
    return out


def test_block_product_equals_newtons_dense_product():
    specs = synthetic_robots(3, 16, seed=2, voxel_size=0.04)
    sim = build_simulation(specs, SimConfig(voxel_size=0.04, block_mass_product=False), device="cpu")
    sim.step(torch.full((sim.joint_count,), 0.5))  # M and J of a moved pose
    solver = sim.solver
    dense = solver.P.numpy().copy()
    assert np.count_nonzero(dense) > 0
    P = wp.zeros_like(solver.P)
    wp.launch(articulation.block_diagonal_mass_product, dim=sim.model.articulation_count, device="cpu",
              inputs=[solver.articulation_M_rows, solver.articulation_J_cols, solver.articulation_M_start,
                      solver.articulation_J_start, solver.M, solver.J], outputs=[P])
    np.testing.assert_array_equal(P.numpy(), dense)
    # and a hand check of one entry: row 7 (body 1) meets only body 1's 6x6 block
    M, J = solver.M.numpy(), solver.J.numpy()
    rows, cols = int(solver.articulation_M_rows.numpy()[0]), int(solver.articulation_J_cols.numpy()[0])
    m0, j0 = int(solver.articulation_M_start.numpy()[0]), int(solver.articulation_J_start.numpy()[0])
    Ma = M[m0 : m0 + rows * rows].reshape(rows, rows).astype(np.float64)
    Ja = J[j0 : j0 + rows * cols].reshape(rows, cols).astype(np.float64)
    assert np.all(Ma[6:12, :6] == 0) and np.all(Ma[6:12, 12:] == 0)  # block diagonal
    np.testing.assert_allclose(P.numpy()[j0 : j0 + rows * cols].reshape(rows, cols), Ma @ Ja, rtol=1e-5, atol=1e-6)  # float32 sums


def test_rollouts_with_either_product_are_bit_identical():
    specs = synthetic_robots(3, 16, seed=2, voxel_size=0.04)
    block = build_simulation(specs, SimConfig(voxel_size=0.04), device="cpu")
    dense = build_simulation(specs, SimConfig(voxel_size=0.04, block_mass_product=False), device="cpu")
    actions = np.random.default_rng(5).uniform(-1.2, 1.2, size=(3, block.joint_count)).astype(np.float32)
    for (xa, pa, qa), (xb, pb, qb) in zip(_rollout(block, actions), _rollout(dense, actions)):
        assert torch.equal(xa, xb) and torch.equal(pa, pb) and torch.equal(qa, qb)
    assert not torch.equal(xa, torch.as_tensor(block.x_initial.numpy())), "nothing moved"
