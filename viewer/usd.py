"""USD export of a compiled design: voxel surface meshes with materials, bones as UsdPhysics rigid
bodies, joints as UsdPhysics revolute joints, and optionally a recorded rollout as time samples.

Stage layout (metersPerUnit 1, upAxis Z, default prim ``/Robot``)::

    /Robot                    Xform, PhysicsArticulationRootAPI
      /Looks/<part>_material  UsdPreviewSurface per part (soft translucent, one colour per bone)
      /soft                   Mesh of the soft tissue (visual only: UsdPhysics has no soft bodies)
      /bone_<b>               Xform at the bone's COM, PhysicsRigidBodyAPI + PhysicsMassAPI
        /mesh                 the bone's voxel surface (PhysicsCollisionAPI, convex hull), body frame
      /joints/joint_<j>       PhysicsRevoluteJoint, body0 = parent bone, body1 = child bone, axis X
                              of the joint frame, limits in degrees
    /PhysicsScene             gravity -Z

``pxr`` is imported inside the functions: importing this module needs only numpy.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

import numpy as np

from eco.files import fsync_directory
from eco.viewer.mesh import SOFT_OPACITY, PartMesh, deform_vertices, spec_meshes


# ---- small rotation helpers (numpy) ------------------------------------------------------------
def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3) or a batch (..., 3, 3).

    Computed from the largest of 4w², 4x², 4y², 4z² (robust near 180 degree rotations).
    """
    r = np.asarray(r, dtype=np.float64)
    m = r.reshape(-1, 3, 3)
    t = np.stack([m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2], m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    case = np.argmax(np.stack([t[:, 0], t[:, 1] - t[:, 2] - t[:, 3], t[:, 2] - t[:, 1] - t[:, 3],
                               t[:, 3] - t[:, 1] - t[:, 2]], axis=1), axis=1)
    q = np.empty((len(m), 4))
    for n, (a, c) in enumerate(zip(m, case)):
        if c == 0:
            s = 2 * np.sqrt(max(1 + a[0, 0] + a[1, 1] + a[2, 2], 1e-300))
            q[n] = [s / 4, (a[2, 1] - a[1, 2]) / s, (a[0, 2] - a[2, 0]) / s, (a[1, 0] - a[0, 1]) / s]
        elif c == 1:
            s = 2 * np.sqrt(max(1 + a[0, 0] - a[1, 1] - a[2, 2], 1e-300))
            q[n] = [(a[2, 1] - a[1, 2]) / s, s / 4, (a[0, 1] + a[1, 0]) / s, (a[0, 2] + a[2, 0]) / s]
        elif c == 2:
            s = 2 * np.sqrt(max(1 - a[0, 0] + a[1, 1] - a[2, 2], 1e-300))
            q[n] = [(a[0, 2] - a[2, 0]) / s, (a[0, 1] + a[1, 0]) / s, s / 4, (a[1, 2] + a[2, 1]) / s]
        else:
            s = 2 * np.sqrt(max(1 - a[0, 0] - a[1, 1] + a[2, 2], 1e-300))
            q[n] = [(a[1, 0] - a[0, 1]) / s, (a[0, 2] + a[2, 0]) / s, (a[1, 2] + a[2, 1]) / s, s / 4]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def frame_with_x_axis(axis: np.ndarray) -> np.ndarray:
    """A right-handed rotation matrix whose first column is the unit vector ``axis``."""
    x = np.asarray(axis, dtype=np.float64)
    x = x / np.linalg.norm(x)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def principal_inertia(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonalise a symmetric inertia tensor: (principal moments (3,), rotation (3, 3), det +1).

    The columns of the rotation are the principal axes in the body frame, so
    ``inertia == R @ diag(moments) @ R.T``.
    """
    moments, axes = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return np.maximum(moments, 0.0), axes


def rigid_fit(rest: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform (Kabsch): ``current ≈ rest @ R.T + t``; batched over frames.

    ``rest`` (M, 3), ``current`` (F, M, 3). Returns R (F, 3, 3), t (F, 3).
    """
    rest = np.asarray(rest, dtype=np.float64)
    current = np.asarray(current, dtype=np.float64)
    c0 = rest.mean(axis=0)
    c1 = current.mean(axis=1)
    h = np.einsum("mi,fmj->fij", rest - c0, current - c1[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", u, vt)))
    fix = np.ones((len(d), 3))
    fix[:, 2] = d
    r = np.einsum("fji,fj,fkj->fik", vt, fix, u)  # V diag(1,1,d) U^T
    t = c1 - np.einsum("fij,j->fi", r, c0)
    return r, t


# ---- the stage -----------------------------------------------------------------------------------
def _material(stage, path: str, color: tuple[int, int, int], opacity: float):
    from pxr import Gf, Sdf, UsdShade

    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, path + "/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*(c / 255.0 for c in color)))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material


def _mesh(stage, path: str, part: PartMesh, offset: np.ndarray, material):
    from pxr import UsdGeom, UsdShade, Vt

    mesh = UsdGeom.Mesh.Define(stage, path)
    points = (part.vertices.astype(np.float64) - offset).astype(np.float32)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(part.faces), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(part.faces.reshape(-1).astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(mesh.GetPointsAttr().Get()))
    mesh.CreateDisplayColorAttr([tuple(c / 255.0 for c in part.color)])
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    return mesh


def _gf_quat(q):
    from pxr import Gf

    return Gf.Quatf(float(q[0]), Gf.Vec3f(float(q[1]), float(q[2]), float(q[3])))


def design_to_usd(spec, path: str | Path, rollout: dict[str, np.ndarray] | None = None, *,
                  collision: bool = True, name: str = "Robot") -> Path:
    """Write a ``RobotSpec`` as a USD stage at ``path`` (``.usd``, ``.usda`` or ``.usdc``).

    ``rollout``: optional recorded rollout (``com`` (F, 3), ``offset`` (F, N, 3), ``voxel_coords``
    (N, 3), ``frame_dt``) of this design, written as time samples: bone transforms (rigid fit of
    each bone's voxels) and soft tissue mesh points. ``collision``: bone meshes get
    PhysicsCollisionAPI (convex hull approximation). Returns the path written.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # written to a hidden sibling with the same suffix (USD picks the format from it) and moved
    # over ``path`` only once complete: a failed export leaves an existing file as it was
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}{path.suffix}")
    try:
        try:
            _write_stage(Usd, Gf, Sdf, UsdGeom, UsdPhysics, spec, tmp, rollout, collision=collision, name=name)
        except Exception as err:  # noqa: BLE001 (pxr raises its own Tf.ErrorException, a multi-line C++ report)
            if not type(err).__module__.startswith("pxr"):
                raise
            lines = [line.strip() for line in str(err).splitlines() if line.strip()]
            why = next((line.rsplit(" : ", 1)[-1].strip("'") for line in lines if " : " in line), "USD could not save it")
            raise OSError(f"cannot write {path}: {why}") from None
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_directory(path.parent)
    return path


def _write_stage(Usd, Gf, Sdf, UsdGeom, UsdPhysics, spec, path: Path, rollout, *, collision: bool, name: str) -> None:
    """The body of ``design_to_usd``: build and save the stage at ``path`` (a new file)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)

    root_path = f"/{name}"
    root = UsdGeom.Xform.Define(stage, root_path)
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("component")
    UsdPhysics.ArticulationRootAPI.Apply(root.GetPrim())
    scene = UsdPhysics.Scene.Define(stage, "/PhysicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0, 0, -1))
    scene.CreateGravityMagnitudeAttr(9.81)
    UsdGeom.Scope.Define(stage, f"{root_path}/Looks")
    UsdGeom.Scope.Define(stage, f"{root_path}/joints")

    parts = spec_meshes(spec)
    frames = _rollout_frames(spec, rollout) if rollout is not None else None
    if frames is not None:
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(len(frames) - 1)
        stage.SetTimeCodesPerSecond(1.0 / float(rollout["frame_dt"]))

    com = np.asarray(spec.bone_com, dtype=np.float64)
    rest = spec.voxel_positions
    for part in parts:
        material = _material(stage, f"{root_path}/Looks/{part.name}_material", part.color,
                             SOFT_OPACITY if part.bone < 0 else 1.0)
        if part.bone < 0:
            mesh = _mesh(stage, f"{root_path}/soft", part, np.zeros(3), material)
            if frames is not None:
                verts = deform_vertices(part.corner_index, spec.voxel_coords, frames, spec.grid_size, spec.voxel_size)
                points, extent = mesh.GetPointsAttr(), mesh.GetExtentAttr()
                for f, v in enumerate(verts):
                    points.Set(v, Usd.TimeCode(f))
                    extent.Set(UsdGeom.Mesh.ComputeExtent(v), Usd.TimeCode(f))
            continue
        b = part.bone
        body_path = f"{root_path}/{part.name}"
        body = UsdGeom.Xform.Define(stage, body_path)
        translate = body.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        orient = body.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        translate.Set(Gf.Vec3d(*com[b]))
        orient.Set(Gf.Quatf(1.0))
        prim = body.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        mass = UsdPhysics.MassAPI.Apply(prim)
        moments, axes = principal_inertia(np.asarray(spec.bone_inertia[b], dtype=np.float64))
        mass.CreateMassAttr(float(spec.bone_mass[b]))
        mass.CreateCenterOfMassAttr(Gf.Vec3f(0, 0, 0))
        mass.CreateDiagonalInertiaAttr(Gf.Vec3f(*moments.astype(float)))
        mass.CreatePrincipalAxesAttr(_gf_quat(matrix_to_quat(axes)))
        mesh = _mesh(stage, f"{body_path}/mesh", part, com[b], material)
        if collision:
            UsdPhysics.CollisionAPI.Apply(mesh.GetPrim())
            UsdPhysics.MeshCollisionAPI.Apply(mesh.GetPrim()).CreateApproximationAttr(UsdPhysics.Tokens.convexHull)
        if frames is not None:
            mine = spec.voxel_bone == b
            r, t = rigid_fit(rest[mine], frames[:, mine])
            positions = np.einsum("fij,j->fi", r, com[b]) + t
            quats = matrix_to_quat(r)
            for f in range(len(frames)):
                translate.Set(Gf.Vec3d(*positions[f]), Usd.TimeCode(f))
                orient.Set(_gf_quat(quats[f]), Usd.TimeCode(f))

    for j in range(spec.joint_count):
        parent, child = int(spec.joint_parent[j]), int(spec.joint_child[j])
        joint = UsdPhysics.RevoluteJoint.Define(stage, f"{root_path}/joints/joint_{j}")
        joint.CreateBody0Rel().SetTargets([Sdf.Path(f"{root_path}/bone_{parent}")])
        joint.CreateBody1Rel().SetTargets([Sdf.Path(f"{root_path}/bone_{child}")])
        anchor = np.asarray(spec.joint_anchor[j], dtype=np.float64)
        rot = _gf_quat(matrix_to_quat(frame_with_x_axis(spec.joint_axis[j])))
        joint.CreateLocalPos0Attr(Gf.Vec3f(*(anchor - com[parent])))
        joint.CreateLocalRot0Attr(rot)
        joint.CreateLocalPos1Attr(Gf.Vec3f(*(anchor - com[child])))
        joint.CreateLocalRot1Attr(rot)
        joint.CreateAxisAttr(UsdPhysics.Tokens.x)
        joint.CreateLowerLimitAttr(float(np.degrees(spec.joint_lower[j])))
        joint.CreateUpperLimitAttr(float(np.degrees(spec.joint_upper[j])))

    root.GetPrim().SetCustomDataByKey("eco:grid_size", int(spec.grid_size))
    root.GetPrim().SetCustomDataByKey("eco:voxel_size", float(spec.voxel_size))
    if not stage.GetRootLayer().Save():
        raise OSError(f"USD could not save the stage to {path}")


def _rollout_frames(spec, rollout: dict[str, np.ndarray]) -> np.ndarray:
    """Voxel centres (F, N, 3) [m] of a rollout, reordered to the spec's voxel order."""
    coords = np.asarray(rollout["voxel_coords"], dtype=np.int64)
    positions = np.asarray(rollout["com"], dtype=np.float64)[:, None, :] + np.asarray(rollout["offset"], dtype=np.float64)
    g = spec.grid_size
    lookup = np.full((g,) * 3, -1, dtype=np.int64)
    lookup[coords[:, 0], coords[:, 1], coords[:, 2]] = np.arange(len(coords))
    sc = spec.voxel_coords
    order = lookup[sc[:, 0], sc[:, 1], sc[:, 2]]
    if len(coords) != spec.voxel_count or np.any(order < 0):
        raise ValueError("the rollout's voxels do not match the design's voxels; was it recorded for another design?")
    return positions[:, order]


def check_compliance(path: str | Path) -> list[str]:
    """What ``usdchecker`` reports on a file, as messages; [] when it passes.

    usd-core 26 ships ``usdchecker``'s checks as the UsdValidation framework (the Python
    ComplianceChecker is gone): this runs every registered validator on the opened stage and
    returns its errors and warnings.
    """
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [f"{e.GetType()}: {e.GetMessage()}" for e in errors if not e.HasNoError()]
