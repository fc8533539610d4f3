"""The structure-aware P = M J and H = J^T P of Featherstone's mass matrix
(``kernels/articulation.py``, ``eco/sim/mass_matrix.py``) against Newton's dense products: the
same P and H and, over a rollout, the same trajectory, bit for bit."""

import numpy as np
import torch
import warp as wp
from newton.solvers import SolverFeatherstone

from eco.kernels import articulation
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import synthetic_robots
from eco.sim.mass_matrix import MassMatrixStructure, StructuredFeatherstone


def _rollout(sim, actions):
    sim.reset()
    out = []
    for a in actions:
        sim.step(torch.as_tensor(a))
        out.append((sim.obs.voxel_position.clone(), sim.obs.bone_pose.clone(), sim.obs.joint_angle.clone()))
    return out


def _dense_sim():
    specs = synthetic_robots(3, 16, seed=2, voxel_size=0.04)
    sim = build_simulation(specs, SimConfig(voxel_size=0.04, block_mass_product=False), device="cpu")
    sim.step(torch.full((sim.model.joint_count,), 0.5))  # M and J of a moved pose
    return sim


def _articulation(solver, name, flat, a, rows, cols):
    start = int(getattr(solver, f"articulation_{name}_start").numpy()[a])
    return flat[start : start + rows * cols].reshape(rows, cols)


def test_structured_products_equal_newtons_dense_products():
    sim = _dense_sim()
    solver = sim.solver.featherstone
    assert type(solver) is SolverFeatherstone  # block_mass_product=False: Newton's own launches
    dense_P, dense_H = solver.P.numpy().copy(), solver.H.numpy().copy()
    assert np.count_nonzero(dense_P) > 0 and np.count_nonzero(dense_H) > 0
    structure = MassMatrixStructure(sim.model.newton, solver)
    P, H = wp.zeros_like(solver.P), wp.zeros_like(solver.H)
    wp.launch(articulation.sparse_mass_product, dim=P.shape[0], device="cpu",
              inputs=[structure.p_terms, solver.M, solver.J], outputs=[P])
    np.testing.assert_array_equal(P.numpy(), dense_P)
    wp.launch(articulation.sparse_mass_matrix, dim=H.shape[0], device="cpu",
              inputs=[structure.h_terms, structure.h_body_start, structure.h_body_row, solver.J, P], outputs=[H])
    np.testing.assert_array_equal(H.numpy(), dense_H)
    # and by hand in float64: M block diagonal, J zero outside the ancestor dofs, H = J^T M J
    M, J = solver.M.numpy(), solver.J.numpy()
    for a in range(sim.model.newton.articulation_count):
        rows, cols = int(solver.articulation_J_rows.numpy()[a]), int(solver.articulation_J_cols.numpy()[a])
        Ma = _articulation(solver, "M", M, a, rows, rows).astype(np.float64)
        Ja = _articulation(solver, "J", J, a, rows, cols).astype(np.float64)
        assert np.all(Ma[6:12, :6] == 0) and np.all(Ma[6:12, 12:] == 0)  # block diagonal
        assert np.all(Ja[:6, 6:] == 0)  # the root body moves with the root's 6 dofs only
        Pa = _articulation(solver, "J", P.numpy(), a, rows, cols)
        Ha = _articulation(solver, "H", H.numpy(), a, cols, cols)
        np.testing.assert_allclose(Pa, Ma @ Ja, rtol=1e-5, atol=1e-6)  # float32 sums
        np.testing.assert_allclose(Ha, Ja.T @ Ma @ Ja, rtol=1e-5, atol=1e-6)


def test_structure_lists_only_the_shared_ancestor_bodies():
    """A chain root -> 1 -> 2 has H's (root dof, last hinge) entry fed by body 2 alone and
    the (hinge 1, hinge 1) entry by bodies 1 and 2; P's hinge columns vanish on the root body."""
    sim = _dense_sim()
    solver, model = sim.solver.featherstone, sim.model.newton
    structure = MassMatrixStructure(model, solver)
    ancestor = model.joint_ancestor.numpy()
    art_start = model.articulation_start.numpy()
    qd = model.joint_qd_start.numpy()
    start, rows = structure.h_body_start.numpy(), structure.h_body_row.numpy()
    p_terms = structure.p_terms.numpy()
    found = False
    for a in range(model.articulation_count):
        j0 = int(art_start[a])
        n = int(solver.articulation_J_cols.numpy()[a])
        h0, jstart = int(solver.articulation_H_start.numpy()[a]), int(solver.articulation_J_start.numpy()[a])
        # a grandchild joint g of the root: g's parent p has the root as its parent
        for g in range(j0 + 1, int(model.articulation_end.numpy()[a])):
            p = int(ancestor[g])
            if p <= j0 or int(ancestor[p]) != j0:
                continue
            found = True
            dof_g, dof_p = int(qd[g] - qd[j0]), int(qd[p] - qd[j0])
            entry = h0 + 0 * n + dof_g  # (root dof 0, hinge g)
            assert rows[start[entry]:start[entry + 1]].tolist() == [6 * (g - j0) * n] + [
                6 * (b - j0) * n for b in range(g + 1, int(model.articulation_end.numpy()[a]))
                if _descends(ancestor, b, g)]
            entry = h0 + dof_p * n + dof_p
            body_rows = rows[start[entry]:start[entry + 1]].tolist()
            assert 6 * (p - j0) * n in body_rows and 6 * (g - j0) * n in body_rows
            assert 0 not in body_rows  # the root body has no hinge dof
            assert all(p_terms[jstart + r * n + dof_g, 0] == -1 for r in range(6))  # root rows, hinge g
        assert p_terms[jstart, 0] >= 0  # root row 0, root dof 0
    assert found, "no articulation with a grandchild joint"


def _descends(ancestor, b, g):
    while b != -1:
        if b == g:
            return True
        b = int(ancestor[b])
    return False


def test_rollouts_with_either_product_are_bit_identical():
    specs = synthetic_robots(3, 16, seed=2, voxel_size=0.04)
    block = build_simulation(specs, SimConfig(voxel_size=0.04), device="cpu")
    dense = build_simulation(specs, SimConfig(voxel_size=0.04, block_mass_product=False), device="cpu")
    assert isinstance(block.solver.featherstone, StructuredFeatherstone)
    actions = np.random.default_rng(5).uniform(-1.2, 1.2, size=(3, block.model.joint_count)).astype(np.float32)
    for (xa, pa, qa), (xb, pb, qb) in zip(_rollout(block, actions), _rollout(dense, actions)):
        assert torch.equal(xa, xb) and torch.equal(pa, pb) and torch.equal(qa, qb)
    assert not torch.equal(xa, torch.as_tensor(block.model.x_initial.numpy())), "nothing moved"
    np.testing.assert_array_equal(block.solver.featherstone.H.numpy(), dense.solver.featherstone.H.numpy())
    assert block.solver.featherstone.product_launches > 0, "the structure-aware kernels did not run"


def test_a_dropped_simulation_frees_its_structured_solver_without_the_garbage_collector():
    """The solver's rebound Newton step reaches it only through a weak reference: no cycle keeps
    a dropped generation's device arrays (M, J, P, H, the Newton model) alive."""
    import gc
    import weakref

    from eco.sim.examples import chain_robot

    sim = build_simulation([chain_robot()], SimConfig(), device="cpu")
    solver = weakref.ref(sim.solver.featherstone)
    assert isinstance(solver(), StructuredFeatherstone) and solver().product_launches > 0
    gc.disable()
    try:
        del sim
        assert solver() is None
    finally:
        gc.enable()
