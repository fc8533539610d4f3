"""The once-per-spring lattice forces (``kernels/lattice.py: lattice_link_forces``, one thread
per first node over its CSR of springs) against the spring law in float64, spring by spring."""

import numpy as np
import torch
import warp as wp

from eco.kernels import lattice
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import synthetic_robots


def test_spring_csr_lists_every_spring_once_under_its_first_node():
    sim = build_simulation(synthetic_robots(2, 16, seed=3), SimConfig(spring_evaluation="once"), device="cpu")
    lay = sim.model.layout
    start, packed = sim.model.spring_start.numpy(), sim.model.spring_packed.numpy()
    assert start[0] == 0 and start[-1] == sim.model.spring_count and np.all(np.diff(start) >= 0)
    first = np.repeat(np.arange(sim.model.node_count), np.diff(start))
    np.testing.assert_array_equal(first, lay.spring_a)
    np.testing.assert_array_equal(packed >> 2, lay.spring_b)
    np.testing.assert_array_equal(packed & 3, lay.spring_kind)
    assert np.all(lay.spring_a < lay.spring_b)


def test_link_forces_follow_the_spring_law():
    sim = build_simulation(synthetic_robots(2, 16, seed=3), SimConfig(spring_evaluation="once"), device="cpu")
    rng = np.random.default_rng(0)
    for _ in range(3):  # a moved, stretched, moving lattice
        sim.step(torch.as_tensor(rng.uniform(-1.2, 1.2, sim.model.joint_count).astype(np.float32)))
    m, x, v = sim.model, sim.states[0].x, sim.states[0].v
    force = wp.zeros(m.spring_count, wp.vec3, device="cpu")
    wp.launch(lattice.lattice_link_forces, dim=m.node_count, device="cpu",
              inputs=[x, v, m.spring_start, m.spring_packed, m.link_rest, m.link_stiffness, m.link_damping],
              outputs=[force])
    lay = m.layout
    X, Vel = x.numpy().astype(np.float64), v.numpy().astype(np.float64)
    a, b, kind = lay.spring_a, lay.spring_b, lay.spring_kind
    rest, k, c = (np.array(vec, np.float64)[kind] for vec in (m.link_rest, m.link_stiffness, m.link_damping))
    d = X[a] - X[b]
    length = np.linalg.norm(d, axis=1)
    n = d / length[:, None]
    rate = np.einsum("ij,ij->i", Vel[a] - Vel[b], n)
    expected = -(k * (length - rest) + c * rate)[:, None] * n
    got = force.numpy()
    assert np.abs(length - rest).max() > 1e-4, "the lattice did not deform"
    scale = np.abs(expected).max()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6 * scale)  # float32 arithmetic (measured 1.6e-7)
