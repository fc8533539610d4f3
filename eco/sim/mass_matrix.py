"""Featherstone's joint-space mass matrix from its nonzero terms: the index arrays and the solver.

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

``StructuredFeatherstone`` is Newton's ``SolverFeatherstone`` with those two products formed by
the kernels of ``eco/kernels/articulation.py``. Newton 1.8 has no method to override for them:
``SolverFeatherstone.step`` (one method of about 680 lines) launches ``eval_dense_gemm_batched``
twice, inline, between building M and J and the Cholesky factorisation, with no call back into
the solver in between. So the subclass runs Newton's own ``step`` (its code object, not a copy) in a
namespace where the module name ``wp`` is ``_SolverLaunches``: Warp itself for every name but
``launch``, which goes through ``StructuredFeatherstone.launch``. That method sends the two
launches whose arguments are exactly Newton's P = M J and H = J^T P (kernel, every input and the
output, compared by identity) to the structure-aware kernels and every other launch to
``wp.launch`` unchanged. Nothing global is patched: other solvers, threads and Warp's own
``launch`` are untouched (a profiler that wraps ``wp.launch`` still sees every launch). The
namespace is a copy of Newton's module namespace taken when the solver is built.
"""

from __future__ import annotations

import types
import weakref

import newton
import numpy as np
import warp as wp

from eco.kernels import articulation

try:  # the module whose ``step`` forms P and H (the name ``wp`` and the dense kernel live there)
    from newton._src.solvers.featherstone import solver_featherstone as _newton_featherstone
except ImportError:  # pragma: no cover - another Newton layout: StructuredFeatherstone.supported() is False
    _newton_featherstone = None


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


class _SolverLaunches:
    """``wp`` as Newton's Featherstone ``step`` sees it inside a ``StructuredFeatherstone``: every
    attribute is Warp's except ``launch``, which is the solver's (``StructuredFeatherstone.launch``).
    It holds the solver by a weak reference: the solver holds it (through its rebound ``step``),
    and a cycle would keep a dropped solver's device arrays until the garbage collector ran."""

    def __init__(self, solver: StructuredFeatherstone):
        self._solver = weakref.ref(solver)

    def launch(self, *args, **kwargs):
        return self._solver().launch(*args, **kwargs)

    def __getattr__(self, name: str):
        return getattr(wp, name)


class StructuredFeatherstone(newton.solvers.SolverFeatherstone):
    """Newton's Featherstone solver whose mass-matrix products P = M J and H = J^T P are formed
    one thread per entry from their nonzero terms (the module docstring says how and why this way).

    Keywords go to ``SolverFeatherstone``. ``structure`` is the ``MassMatrixStructure`` of the
    model and this solver's offsets; ``product_launches`` counts the products formed here (host
    side, at launch or capture time): tests use it to know that the structure-aware kernels ran.
    """

    @staticmethod
    def supported() -> bool:
        """Whether the installed Newton forms P and H the way this class expects: its Featherstone
        ``step`` reads the module names ``wp`` and ``eval_dense_gemm_batched`` (otherwise use
        ``SolverFeatherstone``)."""
        if _newton_featherstone is None:
            return False
        names = newton.solvers.SolverFeatherstone.step.__code__.co_names
        return "wp" in names and "eval_dense_gemm_batched" in names

    def __init__(self, model: newton.Model, **kwargs):
        if not self.supported():
            raise RuntimeError("this Newton's SolverFeatherstone does not form P = M J with eval_dense_gemm_batched")
        super().__init__(model, **kwargs)
        if not model.joint_count:
            raise ValueError("StructuredFeatherstone needs a model with joints (it has no mass matrix)")
        self.structure = MassMatrixStructure(model, self)
        """Index arrays of P = M J and H = J^T P for this model."""
        self.product_launches = 0
        """Products formed by the structure-aware kernels so far (P and H count one each)."""
        newton_step = newton.solvers.SolverFeatherstone.step
        namespace = dict(vars(_newton_featherstone), wp=_SolverLaunches(self))
        self._newton_step = types.FunctionType(newton_step.__code__, namespace, newton_step.__name__,
                                               newton_step.__defaults__, newton_step.__closure__)
        self._newton_step.__kwdefaults__ = newton_step.__kwdefaults__
        self._dense_gemm = _newton_featherstone.eval_dense_gemm_batched

    def step(self, state_in, state_out, control, contacts, dt: float, **kwargs) -> None:
        """``SolverFeatherstone.step`` (Newton's code), its P and H from ``launch``."""
        self._newton_step(self, state_in, state_out, control, contacts, dt, **kwargs)

    def _product_inputs(self) -> tuple[tuple, tuple]:
        """The inputs of Newton's two ``eval_dense_gemm_batched`` launches, as it passes them:
        P = M J (rows of M, columns of J, rows of J, no transposes, the M, J and P offsets, M, J)
        and H = J^T P (J transposed; the J, P and H offsets; J, P)."""
        p = (self.articulation_M_rows, self.articulation_J_cols, self.articulation_J_rows, False, False,
             self.articulation_M_start, self.articulation_J_start, self.articulation_J_start, self.M, self.J)
        h = (self.articulation_J_cols, self.articulation_J_cols, self.articulation_J_rows, True, False,
             self.articulation_J_start, self.articulation_J_start, self.articulation_H_start, self.J, self.P)
        return p, h

    def launch(self, kernel, *args, **kwargs):
        """``wp.launch`` for Newton's ``step``: its P = M J and H = J^T P launches (recognised by
        the kernel and by every argument being this solver's own, ``_product_inputs``) run the
        structure-aware kernels on the same arrays; any other launch goes to ``wp.launch`` as is."""
        if kernel is self._dense_gemm and not args:
            inputs, outputs = tuple(kwargs.get("inputs", ())), tuple(kwargs.get("outputs", ()))
            p_inputs, h_inputs = self._product_inputs()
            s, device = self.structure, kwargs.get("device")
            if _same(outputs, (self.P,)) and _same(inputs, p_inputs):
                self.product_launches += 1
                return wp.launch(articulation.sparse_mass_product, dim=self.P.shape[0], device=device,
                                 inputs=[s.p_terms, self.M, self.J], outputs=[self.P])
            if _same(outputs, (self.H,)) and _same(inputs, h_inputs):
                self.product_launches += 1
                return wp.launch(articulation.sparse_mass_matrix, dim=self.H.shape[0], device=device,
                                 inputs=[s.h_terms, s.h_body_start, s.h_body_row, self.J, self.P], outputs=[self.H])
        return wp.launch(kernel, *args, **kwargs)


def _same(a: tuple, b: tuple) -> bool:
    """The two argument lists hold the same objects, position by position."""
    return len(a) == len(b) and all(x is y for x, y in zip(a, b))
