"""Featherstone's joint-space mass matrix, the structure-aware step (``@wp.kernel`` only).

Newton's ``SolverFeatherstone`` forms H = J^T M J in two dense products per articulation, the
first P = M J over the whole (6B x 6B) spatial mass matrix M, although M is block diagonal (one
6x6 spatial inertia per body). ``block_diagonal_mass_product`` forms the same P from the
diagonal blocks alone: row i of P only meets the block of body i // 6, so the product costs
36 B n instead of 36 B^2 n multiply-adds (B bodies, n degrees of freedom). The terms it skips
are exact zeros: each entry is summed over the same nonzero terms in the same order, so P is
bit for bit the dense product's whenever J is finite (``tests/test_sim_mass_product.py``).
"""

import warp as wp


@wp.kernel
def block_diagonal_mass_product(
    M_rows: wp.array(dtype=wp.int32),
    J_cols: wp.array(dtype=wp.int32),
    M_start: wp.array(dtype=wp.int32),
    J_start: wp.array(dtype=wp.int32),
    M: wp.array(dtype=float),
    J: wp.array(dtype=float),
    P: wp.array(dtype=float),
):
    """P = M J for articulation ``tid`` (row-major; M (6B, 6B) block diagonal, J and P (6B, n));
    P starts where J starts (Newton's layout)."""
    a = wp.tid()
    rows = M_rows[a]
    cols = J_cols[a]
    m0 = M_start[a]
    j0 = J_start[a]
    for i in range(rows):
        block = (i // 6) * 6
        for j in range(cols):
            total = float(0.0)
            for k in range(block, block + 6):
                total += M[m0 + i * rows + k] * J[j0 + k * cols + j]
            P[j0 + i * cols + j] = total + 0.0  # + 0.0: a -0 sum reads +0, as the dense sum's trailing zeros make it
