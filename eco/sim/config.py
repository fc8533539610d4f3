"""Configuration of the physics layer: one frozen dataclass, one docstring per field."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from eco.config import AT_LEAST_1, NON_NEGATIVE, POSITIVE, ConfigError, between, check_fields, checked, invariant, one_of
from eco.morph.spec import BONE_DENSITY, SOFT_DENSITY

DEFAULT_TORQUE_LIMIT = 6.0
"""Motor torque limit [N m] of a simulation whose config leaves ``torque_limit`` None and that no
task set (the reference's motors on flat ground; a task's own default comes from ``eco.tasks``)."""

#: ``rigid_solver``: the articulation solvers of step 5 of a substep (``eco/sim/solver.py``).
RIGID_SOLVERS = ("newton", "fused")

#: ``dt_safety``: a fraction of the explicit stability limit.
SAFETY = between(0, 1, open_low=True, note=" (above 1 the explicit integrator is unstable)")


def control_steps(seconds: float, control_hz: float) -> int:
    """Control steps [-] in ``seconds`` [s] at ``control_hz`` [Hz]: round(seconds x control_hz),
    at least 1. The one place an episode's length in seconds becomes a step count."""
    return max(1, round(seconds * control_hz))


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Material, contact, actuation and stepping parameters of ``eco.sim``.

    Material numbers default to the reference system (Li et al., ICLR 2025); see
    ``shared/spec/reference-facts.md``. All units SI. The lattice is made of central springs, so
    its Poisson ratio is 0.25 whatever the settings (see ``lattice_constants``); the reference's
    0.35 has no field here. Load from YAML with ``eco.config.from_dict(SimConfig, mapping)``.
    """

    voxel_size: float | None = checked(0.01, POSITIVE)
    """Edge length of one voxel [m]. The simulator takes the voxel size from the specs it
    simulates (``eco.sim.layout.spec_voxel_size``; its ``SimModel.config`` carries that value);
    a value here must agree with them (it is a check, and the size the config-only helpers such
    as ``stable_dt`` use before any spec exists). None: whatever the specs say."""
    youngs_modulus: float = checked(3.0e4, POSITIVE)
    """Young's modulus of soft tissue and of soft-bone links [Pa]. Lattice spring stiffnesses are
    ``c * youngs_modulus * voxel_size`` (c from the cubic-lattice elasticity fit), so the bulk
    material has this modulus whatever the voxel size."""
    soft_density: float = checked(SOFT_DENSITY, POSITIVE)
    """Density of soft tissue [kg/m^3] (mass of a soft lattice node = density * voxel_size^3)."""
    bone_density: float = checked(BONE_DENSITY, POSITIVE)
    """Density of bone [kg/m^3]. Bone node masses use it, and each spec's bone masses and inertias
    are rescaled by ``bone_density / spec.bone_density``."""
    damping_ratio: float = checked(0.1, NON_NEGATIVE)
    """Damping ratio of every lattice spring: c = 2 * ratio * sqrt(k * m_soft / 2) [-]. Internal
    (relative-velocity) damping only, so it conserves momentum."""
    tissue_damping: float = checked(10.0, NON_NEGATIVE)
    """Mass-proportional damping of soft tissue relative to its bone [1/s]: each soft node feels
    ``-tissue_damping * m (v - v_b(x))``, v_b the velocity of the rigid motion of the bone nearest
    to it, and that bone the opposite force at the node (momentum is conserved). It damps every
    deformation mode at the rate tissue_damping / 2, the slow body-scale modes that the link
    dampers (stiffness-proportional, ``damping_ratio``) leave ringing for seconds: a 20-layer
    column's axial mode (~7 Hz) decays at 0.4 /s with the links alone. 10 /s gives that mode a
    damping ratio of about 0.1 (loss factor 0.2, the order of soft silicone elastomers) and takes
    its amplitude down by e every 0.2 s; 0 turns it off (and drops soft nodes from the reduction).
    It is applied implicitly (backward Euler of each bone with its soft nodes, using the bone's own
    mass and inertia; ``kernels/coupling.py``): each substep divides a node's velocity relative to
    its bone by about 1 + tissue_damping * dt, stable for every value and every ratio of soft to
    bone mass (explicit, a 2-voxel bone under a 360-voxel column diverged in 7 substeps)."""
    gravity: float = -9.81
    """Gravity along z [m/s^2]."""
    terrain: Literal["flat", "potholes", "none"] = "flat"
    """Ground: ``flat`` plane z = 0; ``potholes`` 0.1 m checkerboard cells alternating 0 and -0.1 m
    over a 10 m x 10 m field centred on each robot's origin (flat at 0 outside); ``none`` no contact."""
    pothole_cell: float = checked(0.1, POSITIVE)
    """Edge length of one pothole cell [m]."""
    pothole_depth: float = checked(0.1, NON_NEGATIVE)
    """Depth of a pothole cell below the ground [m]."""
    pothole_field: float = checked(10.0, POSITIVE)
    """Edge length of the square pothole field [m]."""
    static_friction: float = checked(1.0, NON_NEGATIVE)
    """Coulomb static friction coefficient between a node and the terrain [-]. A touching node is
    held by an elastic tangential anchor (stiffness = the normal contact stiffness) until the
    anchor force exceeds ``static_friction`` times the normal force; then it slides."""
    dynamic_friction: float = checked(0.8, NON_NEGATIVE)
    """Coulomb dynamic (sliding) friction coefficient [-]."""
    contact_stiffness_factor: float = checked(2.0, POSITIVE)
    """Contact penalty stiffness per node, as a multiple of ``youngs_modulus * voxel_size`` [-]
    (k_n = factor * E * a [N/m]), so penetration in voxels is independent of the voxel size."""
    contact_damping_ratio: float = checked(0.5, NON_NEGATIVE)
    """Damping ratio of the node-terrain contact (normal and tangential) relative to the mass the
    contact carries: a soft node's own mass, a bone node's share of its bone's mass among the
    bone's touching nodes (``kernels/contact.py``) [-]."""
    torque_limit: float | None = checked(None, POSITIVE)
    """Motor torque limit [N m]; None: the task's (``eco.tasks``: 6 N m, 10 N m on Potholes, the
    reference's), which a run fills in when it builds its simulations (``Task.sim_config``); a
    simulation built from a ``SimConfig`` alone uses ``DEFAULT_TORQUE_LIMIT``."""
    joint_target_ke: float = checked(10.0, NON_NEGATIVE)
    """PD proportional gain toward the target angle [N m / rad]; capped per hinge at
    0.09 I / dt^2 (omega dt <= 0.3) with I the hinge's effective inertia (armature included)."""
    joint_target_kd: float = checked(0.1, NON_NEGATIVE)
    """PD derivative gain on the joint velocity [N m s / rad]; capped at 0.25 I / dt."""
    joint_limit_ke: float = checked(2000.0, NON_NEGATIVE)
    """Penalty stiffness of the hinge limits [N m / rad] (Featherstone limit spring); capped at
    I / dt^2 (omega dt <= 1). Behind it, every substep puts a hinge that is still past its limit
    back on it and zeroes its outward rate (``kernels/joints.py: hinge_limit_stop``): the capped
    spring alone let the tissue of 16^3 limbs push hinges 0.16 rad past their limits."""
    joint_limit_kd: float = checked(0.05, NON_NEGATIVE)
    """Penalty damping of the hinge limits [N m s / rad]; capped at 0.25 I / dt."""
    joint_armature: float = checked(1.0e-4, NON_NEGATIVE)
    """Rotor inertia of each hinge motor [kg m^2] (Featherstone armature). It bounds the hinge's
    effective inertia from below, so that the PD and limit gains stay explicitly stable at the
    substep even for bones of a few voxels; it is negligible for bones of 100+ voxels."""
    control_hz: float = checked(10.0, POSITIVE)
    """Control frequency [Hz]: actions are read once per control period."""
    dt: float | None = checked(None, POSITIVE)
    """Substep [s]; None derives it from the stiffest node: dt = safety * 2 / omega_max."""
    dt_safety: float = checked(0.5, SAFETY)
    """Safety factor on the explicit stability limit 2 / omega_max when ``dt`` is None [-]."""
    mass_matrix_interval: int | None = checked(None, AT_LEAST_1)
    """Featherstone rebuilds the articulations' joint-space mass matrix (and its Cholesky factor)
    every this many substeps [-]; in between the last one is reused (1 is exact). None derives it
    from ``mass_matrix_max_age``: the largest interval whose reuse spans at most that long."""
    mass_matrix_max_age: float = checked(1.0e-3, POSITIVE)
    """Longest time a mass matrix is reused when ``mass_matrix_interval`` is None [s]. The reuse
    error grows with this age, not with the substep count (measured: free robots under random
    actions drift the same at one age whatever the dt; docs/benchmarks.md), on top of the
    integrator's own O(dt) momentum error. 1 ms keeps the reuse at 1 cm voxels (dt ~0.46 ms,
    interval 2) and exact rebuilds at 2 and 4 cm voxels, where dt alone is ~0.9 and ~1.9 ms."""
    block_mass_product: bool = True
    """Form Featherstone's P = M J and H = J^T P from their nonzero terms only (M's 6x6 body
    blocks, J's ancestor-dof columns; ``kernels/articulation.py``, one thread per entry) instead
    of Newton's dense products (one thread per articulation): the same P and H, bit for bit, for
    B times fewer multiply-adds in P (B bodies of the articulation). False: Newton's own launches."""
    rigid_solver: Literal["newton", "fused"] = invariant("newton", one_of(RIGID_SOLVERS))
    """Who advances the skeletons in step 5 of a substep: ``newton``, Newton's
    ``SolverFeatherstone`` (``block_mass_product`` picks how it forms H); ``fused``, eco's own
    Featherstone step (``eco/sim/articulation_solver.py``, ``kernels/featherstone_fused.py``):
    the same physics (FK, RNEA, the mass matrix reused for ``mass_matrix_interval`` substeps,
    Cholesky, semi-implicit Euler, FK with Newton's velocity conventions) in one launch per
    substep, one thread per robot, instead of Newton's ~15; results differ from ``newton`` by
    float32 rounding (``tests/test_fused_featherstone.py``); with it the PD torques, hinge stops
    and momentum corrections around the step join it in one launch (``rigid_substep_fused``).
    Robots of more than ``MAX_BODIES`` (16) bones are refused."""
    momentum_projection: bool = True
    """After every Featherstone step, shift each robot's bones by one common velocity so that their
    total linear momentum changes by exactly dt x (the forces on them + gravity)
    (``kernels/momentum.py``). Without it the semi-implicit joint-space step leaks momentum at
    O(dt): at 4 cm voxels free robots (no gravity, no ground) under a +-1.4 rad square wave drifted
    0.22 m on average, up to 1.8 m, in 4 s, as much as they travel on the ground."""
    start_gap: float = checked(0.001, NON_NEGATIVE)
    """Height of the lowest voxel's bottom face above the terrain at reset [m]."""
    low_height: float = 0.05
    """Height under which a voxel counts as "low" for the low-voxel fraction [m]."""
    spring_evaluation: Literal["auto", "once", "both_ends"] = "auto"
    """Lattice update path: ``once`` evaluates each spring once into a buffer and gathers it per
    node (half the arithmetic: faster on CPUs); ``both_ends`` lets every node evaluate its own
    springs, its neighbours looked up in its robot's box of cells (no per-spring buffer through
    memory: faster on GPUs); ``auto`` picks ``once`` on CPU and ``both_ends`` on CUDA. Same
    physics; results differ only by floating-point summation order."""
    wrench_chunk: int = checked(64, AT_LEAST_1)
    """Nodes per chunk of the bone-wrench reduction (its first level, one thread per chunk): a
    tiling of the device's work; another value changes only the order of the float sums."""
    wrench_group: int = checked(32, AT_LEAST_1)
    """Chunks per group of the reduction's middle level (one thread per group; a bone's groups are
    then added by one thread per bone): a tiling, like ``wrench_chunk``."""
    wrench_threads: int = checked(1, AT_LEAST_1)
    """Threads per chunk of the reduction's first level: 1, one thread sums a chunk's nodes in
    order (``bone_wrench_partial``); more, a block of that many threads strides over the chunk
    and adds its lanes' sums in a tree (``bone_wrench_partial_block``; on the CPU a block is one
    thread, so the same bits as 1). Like the tiling, it changes only the order of the sums."""
    fault_max_speed: float = checked(50.0, POSITIVE)
    """A robot whose node or bone moves faster than this [m/s] is flagged as exploded."""
    fault_max_distance: float = checked(50.0, POSITIVE)
    """A robot whose node or bone is further than this from its origin [m] is flagged."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)

    def _voxel(self) -> float:
        if self.voxel_size is None:
            raise ConfigError("SimConfig.voxel_size is None (the specs' voxel size): use the SimModel's config "
                             "(``eco.sim.model.resolve_config(specs, config)``) or set voxel_size")
        return self.voxel_size

    def effective_torque_limit(self) -> float:
        """Motor torque limit [N m]: ``torque_limit``, or ``DEFAULT_TORQUE_LIMIT`` where it is None."""
        if self.torque_limit is not None:
            return float(self.torque_limit)
        return DEFAULT_TORQUE_LIMIT

    def lattice_constants(self) -> dict[str, tuple[float, float, float]]:
        """Rest length [m], stiffness [N/m] and damping [N s/m] of face, edge and corner links.

        For a simple cubic lattice of central springs (face k1, edge k2, corner k3, cell a) the
        elastic constants are C11 = (k1 + 2 k2 + 4/3 k3) / a and C12 = C44 = (k2 + 4/3 k3) / a.
        Isotropy (C44 = (C11 - C12) / 2) needs k1 = k2 + 8/3 k3; central springs force the Cauchy
        relation C12 = C44, i.e. Poisson ratio 0.25 (the reference's 0.35 is not reachable without
        non-central terms). With k2 = k3 = k this gives mu = 7/3 k / a = 2 E / 5, so
        k = 6/35 E a and k1 = 22/35 E a.
        """
        a = self._voxel()
        k = 6.0 / 35.0 * self.youngs_modulus * a
        stiffness = (22.0 / 35.0 * self.youngs_modulus * a, k, k)
        rest = (a, a * math.sqrt(2.0), a * math.sqrt(3.0))
        soft_mass = self.soft_density * a**3
        damping = tuple(2.0 * self.damping_ratio * math.sqrt(ki * soft_mass / 2.0) for ki in stiffness)
        return {"rest": rest, "stiffness": stiffness, "damping": damping}

    def contact_stiffness(self) -> float:
        """Normal and tangential (friction anchor) contact stiffness per node [N/m]. The damping
        follows from ``contact_damping_ratio`` and the carried mass inside the kernel."""
        return self.contact_stiffness_factor * self.youngs_modulus * self._voxel()

    def stable_dt(self) -> float:
        """Explicit stability bound times the safety factor [s].

        Gershgorin bound on the lattice stiffness matrix of the stiffest soft node (all 26 links
        plus contact): each link adds k n n^T to the 3x3 diagonal block and a block of norm k off
        the diagonal, so lambda_max <= |sum k n n^T| + sum k + k_contact, with
        sum k n n^T = (2 k1 + 4 k2 + 8/3 k3) I on the full lattice. omega_max = sqrt(lambda / m)
        and symplectic Euler is stable for omega dt < 2.
        """
        lat = self.lattice_constants()
        k1, k2, k3 = lat["stiffness"]
        diagonal = 2 * k1 + 4 * k2 + 8.0 / 3.0 * k3
        off_diagonal = 6 * k1 + 12 * k2 + 8 * k3
        lam = diagonal + off_diagonal + self.contact_stiffness()
        m = min(self.soft_density, self.bone_density) * self._voxel() ** 3
        return self.dt_safety * 2.0 / math.sqrt(lam / m)

    def _requested_dt(self) -> float:
        return self.dt if self.dt is not None else self.stable_dt()

    def effective_mass_matrix_interval(self) -> int:
        """Substeps between mass-matrix rebuilds: ``mass_matrix_interval``, or the largest n >= 1
        with n * dt <= ``mass_matrix_max_age`` (dt the requested substep; the substep used is
        never longer, so the reuse never spans longer than the bound)."""
        if self.mass_matrix_interval is not None:
            return max(1, int(self.mass_matrix_interval))
        return max(1, int(math.floor(self.mass_matrix_max_age / self._requested_dt() + 1e-9)))

    @property
    def control_period(self) -> float:
        """One control period [s]: 1 / ``control_hz``."""
        return 1.0 / self.control_hz

    def substeps_per_period(self) -> int:
        """Substeps per control period: at least period / dt, rounded up to a multiple of
        2 (the double buffers return home) and of the mass-matrix interval (every captured period
        replays the same rebuild pattern)."""
        period = self.control_period
        multiple = math.lcm(2, self.effective_mass_matrix_interval())
        n = max(1, math.ceil(period / self._requested_dt() - 1e-9))
        return multiple * math.ceil(n / multiple)

    def substep_dt(self) -> float:
        """The substep actually used [s]: control period / substeps_per_period()."""
        return self.control_period / self.substeps_per_period()
