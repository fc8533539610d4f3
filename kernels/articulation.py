"""Featherstone's joint-space mass matrix, the structure-aware steps (``@wp.kernel`` only).

Newton's ``SolverFeatherstone`` forms H = J^T M J in two dense products per articulation, one
thread per articulation: P = M J over the whole (6B x 6B) spatial mass matrix M, although M is
block diagonal (one 6x6 spatial inertia per body), then H = J^T P over all 6B rows, although
body b's rows of J are nonzero only in the columns of b's ancestor dofs. The two kernels here
form the same P and H one thread per entry, each summing only the nonzero terms of the dense
sum, in the dense sum's order (index arrays: ``eco.sim.mass_matrix.MassMatrixStructure``). The
terms they skip are exact zeros, so P and H are bit for bit the dense products' whenever M and J
are finite (``tests/test_sim_mass_product.py``).
"""

import warp as wp


@wp.kernel
def sparse_mass_product(
    p_terms: wp.array(dtype=wp.vec3i),
    M: wp.array(dtype=float),
    J: wp.array(dtype=float),
    P: wp.array(dtype=float),
):
    """P = M J, one thread per entry of P (``eco.sim.mass_matrix.MassMatrixStructure``): the
    6-term sum over the entry's body block of M in the dense sum's order, and an exact 0 where the
    entry's column is no ancestor dof of its body (every term is 0 x M there)."""
    e = wp.tid()
    t = p_terms[e]
    total = float(0.0)
    if t[0] >= 0:
        m = t[0]
        j = t[1]
        n = t[2]
        for l in range(6):
            total += M[m + l] * J[j + l * n]
    P[e] = total + 0.0  # + 0.0: a -0 sum reads +0, as the dense sum's trailing zeros make it


@wp.kernel
def sparse_mass_matrix(
    h_terms: wp.array(dtype=wp.vec3i),
    h_body_start: wp.array(dtype=wp.int32),
    h_body_row: wp.array(dtype=wp.int32),
    J: wp.array(dtype=float),
    P: wp.array(dtype=float),
    H: wp.array(dtype=float),
):
    """H = J^T P, one thread per entry (i, j) of H: sum over the rows of the bodies whose
    ancestor dofs hold both i and j, ascending, of J[row, i] P[row, j]. The dense sum's other
    terms are 0 x finite, so this is Newton's ``dense_gemm`` (transpose_A) bit for bit."""
    e = wp.tid()
    t = h_terms[e]
    ci = t[0]
    cj = t[1]
    n = t[2]
    total = float(0.0)
    q = h_body_start[e]
    end = h_body_start[e + 1]
    while q < end:  # a while loop: Warp's runtime ``range`` costs more per iteration on CPUs
        r = h_body_row[q]
        for l in range(6):
            total += J[ci + r + l * n] * P[cj + r + l * n]
        q += 1
    H[e] = total
