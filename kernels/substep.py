"""The per-robot launches of a substep (``SimSolver.step``), one thread per robot (``@wp.kernel`` / ``@wp.func`` only).

Each kernel runs, for robot r, several per-robot and per-hinge pieces of the substep in one
launch: the hinges, bones, coordinates and dofs of robot r are rows ``*_start[r]:*_start[r+1]``
(every ``*_start`` has shape (R+1,)), and every piece touches only its own robot's rows, so one
thread per robot going through them in order computes what one launch per piece did. The pieces
are the ``@wp.func`` of ``joints.py`` (PD torques, hard stops, the skeleton's angular momentum),
``momentum.py`` (the linear-momentum projection), ``robots.py`` (frozen robots) and
``featherstone_fused.py`` (the articulation step and its forward kinematics).

Steps 4, 6 and 7 of a substep are each one ``@wp.func`` of robot r (``*_robot``), launched by a
kernel of the same name without the suffix around Newton's articulation step (step 5);
``rigid_substep_fused`` runs steps 4 to 7 in one launch when the articulation step is eco's
(``SimConfig.rigid_solver = "fused"``; articulation a = robot r): the same functions in the same
order, with the fused step's own forward kinematics (``articulation_fk``) where Newton's masked
``eval_fk`` ran, for the robots a hinge stop moved.
"""

import warp as wp

from .featherstone_fused import articulation_fk, featherstone_articulation
from .joints import hinge_limit_stop, hinge_pd_torque, restore_skeleton_angular_momentum, skeleton_angular_momentum
from .momentum import predict_bone_momentum, project_bone_momentum
from .robots import hold_frozen_robot


@wp.func
def pd_torques_and_predicted_momentum_robot(
    r: int,
    joint_start: wp.array(dtype=wp.int32),
    target: wp.array(dtype=float),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    joint_ke: wp.array(dtype=float),
    joint_kd: wp.array(dtype=float),
    torque_limit: float,
    predict: int,
    bone_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_f: wp.array(dtype=wp.spatial_vector),
    gravity: wp.vec3,
    dt: float,
    robot_fault: wp.array(dtype=wp.int32),
    joint_f: wp.array(dtype=float),
    predicted: wp.array(dtype=wp.vec3),
):
    """Before the articulation step, robot r: the PD torque of each of its hinges into
    ``joint_f`` (dofs,) [N m] (``hinge_pd_torque``; a non-finite target sets ``robot_fault[r]``),
    and, when ``predict`` is nonzero, its bones' linear momentum after the step that the forces
    predict into ``predicted[r]`` [kg m/s] (``predict_bone_momentum``; ``body_f`` complete)."""
    frozen = robot_frozen[r]
    fault = int(0)
    for j in range(joint_start[r], joint_start[r + 1]):
        if hinge_pd_torque(j, frozen, target, joint_coord, joint_dof, joint_lower, joint_upper, joint_q, joint_qd,
                           joint_ke, joint_kd, torque_limit, joint_f) != 0:
            fault = 1
    if fault != 0:
        robot_fault[r] = 1
    if predict != 0:
        predicted[r] = predict_bone_momentum(r, bone_start, body_mass, body_qd, body_f, gravity, dt)


@wp.func
def hinge_stops_robot(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    joint_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    robot_frozen: wp.array(dtype=wp.int32),
    momentum_before: wp.array(dtype=wp.vec3),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    robot_stopped: wp.array(dtype=wp.bool),
):
    """After the articulation step, robot r: its skeleton's angular momentum from the step's
    ``body_q`` / ``body_qd`` into ``momentum_before[r]`` [kg m^2/s], then the hard stop of each of
    its hinges on ``joint_q`` / ``joint_qd`` (``hinge_limit_stop``; none for a frozen robot);
    ``robot_stopped[r]`` is True when one stopped, and the same is returned. The bones' poses and
    twists still are the step's: the forward kinematics of the stopped robots follows
    (``robot_stopped`` is its mask)."""
    momentum_before[r] = skeleton_angular_momentum(r, bone_start, body_mass, body_inertia, body_q, body_qd)
    stopped = int(0)
    if robot_frozen[r] == 0:
        for j in range(joint_start[r], joint_start[r + 1]):
            if hinge_limit_stop(j, joint_coord, joint_dof, joint_lower, joint_upper, joint_q, joint_qd) != 0:
                stopped = 1
    robot_stopped[r] = stopped != 0
    return stopped != 0


@wp.func
def correct_momenta_and_hold_frozen_robot(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    coord_start: wp.array(dtype=wp.int32),
    dof_start: wp.array(dtype=wp.int32),
    root_bone: wp.array(dtype=wp.int32),
    root_dof: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    momentum_before: wp.array(dtype=wp.vec3),
    robot_stopped: wp.array(dtype=wp.bool),
    project: int,
    predicted: wp.array(dtype=wp.vec3),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q_saved: wp.array(dtype=float),
    body_q_saved: wp.array(dtype=wp.transform),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
):
    """After the forward kinematics of the hinge stops, robot r: a frozen robot is held at its
    last healthy state (``hold_frozen_robot``); any other gets back its skeleton's angular momentum
    from before the stops when one stopped (``restore_skeleton_angular_momentum``, from
    ``momentum_before[r]``), then, when ``project`` is nonzero, its bones' linear momentum shifted
    onto ``predicted[r]`` (``project_bone_momentum``), both on ``body_qd`` and the root's
    ``joint_qd``."""
    if robot_frozen[r] != 0:
        hold_frozen_robot(r, coord_start, dof_start, bone_start, joint_q_saved, body_q_saved, joint_q, joint_qd,
                          body_q, body_qd)
    else:
        if robot_stopped[r]:
            restore_skeleton_angular_momentum(r, bone_start, root_bone, root_dof, body_mass, body_inertia, body_q,
                                              momentum_before[r], body_qd, joint_qd)
        if project != 0:
            project_bone_momentum(r, bone_start, root_dof, body_mass, predicted[r], body_qd, joint_qd)


@wp.kernel
def pd_torques_and_predicted_momentum(
    joint_start: wp.array(dtype=wp.int32),
    target: wp.array(dtype=float),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    joint_ke: wp.array(dtype=float),
    joint_kd: wp.array(dtype=float),
    torque_limit: float,
    predict: int,
    bone_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_f: wp.array(dtype=wp.spatial_vector),
    gravity: wp.vec3,
    dt: float,
    robot_fault: wp.array(dtype=wp.int32),
    joint_f: wp.array(dtype=float),
    predicted: wp.array(dtype=wp.vec3),
):
    """Step 4 of a substep for robot ``tid`` (``pd_torques_and_predicted_momentum_robot``)."""
    pd_torques_and_predicted_momentum_robot(wp.tid(), joint_start, target, joint_coord, joint_dof, joint_lower,
                                            joint_upper, robot_frozen, joint_q, joint_qd, joint_ke, joint_kd,
                                            torque_limit, predict, bone_start, body_mass, body_qd, body_f, gravity, dt,
                                            robot_fault, joint_f, predicted)


@wp.kernel
def hinge_stops(
    bone_start: wp.array(dtype=wp.int32),
    joint_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    robot_frozen: wp.array(dtype=wp.int32),
    momentum_before: wp.array(dtype=wp.vec3),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    robot_stopped: wp.array(dtype=wp.bool),
):
    """Step 6 of a substep for robot ``tid``, the forward kinematics left to the caller (``hinge_stops_robot``)."""
    hinge_stops_robot(wp.tid(), bone_start, joint_start, body_mass, body_inertia, body_q, body_qd, joint_coord,
                      joint_dof, joint_lower, joint_upper, robot_frozen, momentum_before, joint_q, joint_qd,
                      robot_stopped)


@wp.kernel
def correct_momenta_and_hold_frozen(
    bone_start: wp.array(dtype=wp.int32),
    coord_start: wp.array(dtype=wp.int32),
    dof_start: wp.array(dtype=wp.int32),
    root_bone: wp.array(dtype=wp.int32),
    root_dof: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    momentum_before: wp.array(dtype=wp.vec3),
    robot_stopped: wp.array(dtype=wp.bool),
    project: int,
    predicted: wp.array(dtype=wp.vec3),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q_saved: wp.array(dtype=float),
    body_q_saved: wp.array(dtype=wp.transform),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
):
    """Step 7 of a substep for robot ``tid`` (``correct_momenta_and_hold_frozen_robot``)."""
    correct_momenta_and_hold_frozen_robot(wp.tid(), bone_start, coord_start, dof_start, root_bone, root_dof, body_mass,
                                          body_inertia, momentum_before, robot_stopped, project, predicted,
                                          robot_frozen, joint_q_saved, body_q_saved, body_q, body_qd, joint_q, joint_qd)


@wp.kernel(enable_backward=False)
def rigid_substep_fused(
    # eco's robots and hinges (SimModel), robot r's rows *_start[r]:*_start[r+1]
    bone_start: wp.array(dtype=wp.int32),
    joint_start: wp.array(dtype=wp.int32),
    coord_start: wp.array(dtype=wp.int32),
    dof_start: wp.array(dtype=wp.int32),
    root_bone: wp.array(dtype=wp.int32),
    root_dof: wp.array(dtype=wp.int32),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_ke: wp.array(dtype=float),
    joint_kd: wp.array(dtype=float),
    torque_limit: float,
    project: int,
    gravity: wp.vec3,
    target: wp.array(dtype=float),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q_saved: wp.array(dtype=float),
    body_q_saved: wp.array(dtype=wp.transform),
    # Newton's model of the articulations (articulation r = robot r)
    articulation_start: wp.array(dtype=int),
    articulation_end: wp.array(dtype=int),
    joint_q_start: wp.array(dtype=int),
    joint_qd_start: wp.array(dtype=int),
    joint_ancestor: wp.array(dtype=int),
    joint_child: wp.array(dtype=int),
    joint_X_p: wp.array(dtype=wp.transform),
    joint_X_c: wp.array(dtype=wp.transform),
    joint_axis: wp.array(dtype=wp.vec3),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_world: wp.array(dtype=wp.int32),
    world_gravity: wp.array(dtype=wp.vec3),
    joint_limit_lower: wp.array(dtype=float),
    joint_limit_upper: wp.array(dtype=float),
    joint_limit_ke: wp.array(dtype=float),
    joint_limit_kd: wp.array(dtype=float),
    joint_damping: wp.array(dtype=float),
    joint_armature: wp.array(dtype=float),
    # the input state
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_f: wp.array(dtype=wp.spatial_vector),
    dt: float,
    refresh: int,
    # outputs
    robot_fault: wp.array(dtype=wp.int32),
    joint_f: wp.array(dtype=float),
    predicted: wp.array(dtype=wp.vec3),
    body_q_in: wp.array(dtype=wp.transform),
    L: wp.array3d(dtype=float),
    momentum_before: wp.array(dtype=wp.vec3),
    robot_stopped: wp.array(dtype=wp.bool),
    joint_q_out: wp.array(dtype=float),
    joint_qd_out: wp.array(dtype=float),
    body_q_out: wp.array(dtype=wp.transform),
    body_qd_out: wp.array(dtype=wp.spatial_vector),
):
    """Steps 4 to 7 of a substep for robot r = ``tid`` (module docstring): PD torques into
    ``joint_f`` and the predicted momentum (``pd_torques_and_predicted_momentum_robot``), the
    Featherstone step from (``joint_q``, ``joint_qd``, ``body_f``) into the ``*_out`` arrays
    (``featherstone_articulation``, ``refresh`` 1: rebuild ``L[r]``; writes ``body_q_in``), the
    hinge stops (``hinge_stops_robot``) and, when one stopped, the forward kinematics of the
    robot's ``joint_q_out`` / ``joint_qd_out`` (``articulation_fk``: Newton's ``eval_fk``), then the
    momentum corrections or the frozen hold (``correct_momenta_and_hold_frozen_robot``)."""
    r = wp.tid()
    pd_torques_and_predicted_momentum_robot(r, joint_start, target, joint_coord, joint_dof, joint_lower, joint_upper,
                                            robot_frozen, joint_q, joint_qd, joint_ke, joint_kd, torque_limit, project,
                                            bone_start, body_mass, body_qd, body_f, gravity, dt, robot_fault, joint_f,
                                            predicted)
    featherstone_articulation(r, articulation_start, articulation_end, joint_q_start, joint_qd_start, joint_ancestor,
                              joint_child, joint_X_p, joint_X_c, joint_axis, body_mass, body_inertia, body_world,
                              world_gravity, joint_limit_lower, joint_limit_upper, joint_limit_ke, joint_limit_kd,
                              joint_damping, joint_armature, joint_f, joint_q, joint_qd, body_f, dt, refresh, body_q_in,
                              L, joint_q_out, joint_qd_out, body_q_out, body_qd_out)
    if hinge_stops_robot(r, bone_start, joint_start, body_mass, body_inertia, body_q_out, body_qd_out, joint_coord,
                         joint_dof, joint_lower, joint_upper, robot_frozen, momentum_before, joint_q_out, joint_qd_out,
                         robot_stopped):
        articulation_fk(r, articulation_start, articulation_end, joint_q_start, joint_qd_start, joint_ancestor,
                        joint_child, joint_X_p, joint_X_c, joint_axis, joint_q_out, joint_qd_out, body_q_out,
                        body_qd_out)
    correct_momenta_and_hold_frozen_robot(r, bone_start, coord_start, dof_start, root_bone, root_dof, body_mass,
                                          body_inertia, momentum_before, robot_stopped, project, predicted,
                                          robot_frozen, joint_q_saved, body_q_saved, body_q_out, body_qd_out,
                                          joint_q_out, joint_qd_out)
