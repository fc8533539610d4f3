"""The sparsity of Featherstone's joint-space mass matrix products, as index arrays (host side).

Newton's ``SolverFeatherstone`` forms H = J^T M J per articulation in two dense products,
P = M J and H = J^T P (``J`` (6B, n) row-major, B bodies = joints, n dofs; ``M`` (6B, 6B)
block diagonal). Row block b of J (body b's 6 rows) is nonzero only in the columns of the dofs
of b's ancestor joints (b's own included): Newton's ``eval_rigid_jacobian`` writes just those
and the rest of J stays the zeros it was allocated with. ``MassMatrixStructure`` lists, for the
kernels of ``eco/kernels/articulation.py``:

- per entry of P (J's layout): where its 6-term sum over body b's block starts in M and in J,
  or that the column is not an ancestor dof of b (P is then exactly 0),
- per entry (i, j) of H: the bodies b whose ancestor dofs hold both i and j, in ascending order
  (the rows the dense sum meets nonzero terms in), as J offsets of their first row.

Every skipped term of the dense sums is an exact zero (0 x finite), so both products equal
Newton's dense ones bit for bit while J, M are finite (``tests/test_sim_mass_product.py``).
"""

from __future__ import annotations

import numpy as np
import warp as wp


class MassMatrixStructure:
    """Index arrays of the structure-aware P = M J and H = J^T P (module docstring) for one
    Newton model and its ``SolverFeatherstone`` (which owns the M, J, P, H offsets).

    Arrays (int32, on the model's device): ``p_terms`` (len(J), 3): M index of the entry's row
    in its body block, J index of the block's first row in the entry's column, n (J's row
    stride); the M index is -1 where P is 0. ``h_terms`` (len(H), 3): J index of row 0 in column
    i, in column j, n. ``h_body_start`` (len(H) + 1,) CSR into ``h_body_row`` (J offsets 6 b n
    of the shared bodies' first rows, ascending).
    """

    def __init__(self, model, solver):
        A = model.articulation_count
        art_start = model.articulation_start.numpy()[:A].astype(np.int64)
        art_end = model.articulation_end.numpy().astype(np.int64)
        qd_start = model.joint_qd_start.numpy().astype(np.int64)
        ancestor = model.joint_ancestor.numpy().astype(np.int64)
        J_start = solver.articulation_J_start.numpy().astype(np.int64)
        M_start = solver.articulation_M_start.numpy().astype(np.int64)
        H_start = solver.articulation_H_start.numpy().astype(np.int64)
        J_size, H_size = int(solver.J.shape[0]), int(solver.H.shape[0])
        p_terms = np.zeros((J_size, 3), np.int64)
        h_terms = np.zeros((H_size, 3), np.int64)
        h_rows: list[list[int]] = [[] for _ in range(H_size)]
        for a in range(A):
            j0, j1 = int(art_start[a]), int(art_end[a])
            bodies = j1 - j0
            d0 = int(qd_start[j0])
            n = int(qd_start[j1]) - d0
            if n == 0:
                continue
            rows = 6 * bodies
            # mask[b, c]: column c is a dof of an ancestor joint of body b (b's own included)
            mask = np.zeros((bodies, n), bool)
            for b in range(bodies):
                k = j0 + b
                while k != -1:
                    mask[b, int(qd_start[k]) - d0 : int(qd_start[k + 1]) - d0] = True
                    k = int(ancestor[k])
            r = np.arange(rows)
            b_of_row = r // 6
            block = 6 * b_of_row
            c = np.arange(n)
            e = int(J_start[a]) + r[:, None] * n + c[None, :]  # P and J entries of this articulation
            m_index = np.where(mask[b_of_row][:, :], (int(M_start[a]) + r * rows + block)[:, None], -1)
            p_terms[e.reshape(-1), 0] = m_index.reshape(-1)
            p_terms[e.reshape(-1), 1] = (int(J_start[a]) + block[:, None] * n + c[None, :]).reshape(-1)
            p_terms[e.reshape(-1), 2] = n
            h0 = int(H_start[a])
            for i in range(n):
                for j in range(n):
                    h = h0 + i * n + j
                    h_terms[h] = (int(J_start[a]) + i, int(J_start[a]) + j, n)
                    h_rows[h] = [6 * b * n for b in range(bodies) if mask[b, i] and mask[b, j]]
        counts = np.array([len(x) for x in h_rows], np.int64)
        h_body_start = np.concatenate([[0], np.cumsum(counts)])
        h_body_row = np.array([v for x in h_rows for v in x], np.int64)
        for name, arr in (("P", p_terms), ("H", h_terms), ("H rows", h_body_row)):
            if arr.size and arr.max() >= 2**31:
                raise ValueError(f"mass matrix too large for int32 {name} indices")
        dev = model.device
        self.p_terms = wp.array(p_terms.astype(np.int32), dtype=wp.vec3i, device=dev)
        """(len(J),) vec3i per P entry: M index (-1: P is 0), J index of the block's first row, n."""
        self.h_terms = wp.array(h_terms.astype(np.int32), dtype=wp.vec3i, device=dev)
        """(len(H),) vec3i per H entry (i, j): J index of row 0 in column i, in column j, n."""
        self.h_body_start = wp.array(h_body_start.astype(np.int32), dtype=wp.int32, device=dev)
        """(len(H) + 1,) CSR start of each H entry's shared bodies."""
        self.h_body_row = wp.array(h_body_row.astype(np.int32), dtype=wp.int32, device=dev)
        """J row offsets 6 b n of the shared bodies, ascending per entry."""
