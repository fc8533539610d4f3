"""USD export: stage structure (rigid bodies, revolute joints, materials), animation time samples,
the usdchecker validators, Newton's USD importer, and the ``python -m eco.export`` CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eco.morph import compile_robot, demo_design
from eco.viewer.demo_run import write_demo_run
from eco.viewer.rundata import RunView
from eco.viewer.usd import check_compliance, design_to_usd, quat_to_matrix

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def spec():
    return compile_robot(demo_design("quadruped-radial-8dof", 16), 0.04)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "run"
    write_demo_run(path, grid=16, generations=2, population=6)
    return path


def _quat(q) -> np.ndarray:
    return np.array([q.GetReal(), *q.GetImaginary()])


def _rigid_bodies(stage):
    from pxr import UsdPhysics

    return [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)]


def _revolute_joints(stage):
    from pxr import UsdPhysics

    return [UsdPhysics.RevoluteJoint(p) for p in stage.Traverse() if p.IsA(UsdPhysics.RevoluteJoint)]


def test_stage_structure(spec, tmp_path):
    from pxr import Usd, UsdGeom, UsdPhysics, UsdShade

    path = design_to_usd(spec, tmp_path / "robot.usda")
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetDefaultPrim().GetPath() == "/Robot"
    assert stage.GetDefaultPrim().HasAPI(UsdPhysics.ArticulationRootAPI)

    bodies = _rigid_bodies(stage)
    assert len(bodies) == spec.bone_count
    for b in range(spec.bone_count):
        prim = stage.GetPrimAtPath(f"/Robot/bone_{b}")
        mass = UsdPhysics.MassAPI(prim)
        assert mass.GetMassAttr().Get() == pytest.approx(spec.bone_mass[b], rel=1e-5)
        rot = quat_to_matrix(_quat(mass.GetPrincipalAxesAttr().Get()))
        inertia = rot @ np.diag(np.array(mass.GetDiagonalInertiaAttr().Get())) @ rot.T
        np.testing.assert_allclose(inertia, spec.bone_inertia[b], atol=1e-6 * np.abs(spec.bone_inertia[b]).max())
        xf = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        np.testing.assert_allclose(np.array(xf.ExtractTranslation()), spec.bone_com[b], atol=1e-9)
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/Robot/bone_{b}/mesh"))
        assert len(mesh.GetFaceVertexCountsAttr().Get()) > 0
        assert UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()[0]

    joints = _revolute_joints(stage)
    assert len(joints) == spec.joint_count
    for j, joint in enumerate(joints):
        assert joint.GetPath().name == f"joint_{j}"
        assert joint.GetBody0Rel().GetTargets()[0].name == f"bone_{spec.joint_parent[j]}"
        assert joint.GetBody1Rel().GetTargets()[0].name == f"bone_{spec.joint_child[j]}"
        assert joint.GetAxisAttr().Get() == "X"
        axis = quat_to_matrix(_quat(joint.GetLocalRot0Attr().Get()))[:, 0]
        np.testing.assert_allclose(axis, spec.joint_axis[j], atol=1e-6)
        assert joint.GetLowerLimitAttr().Get() == pytest.approx(np.degrees(spec.joint_lower[j]), rel=1e-5)
        assert joint.GetUpperLimitAttr().Get() == pytest.approx(np.degrees(spec.joint_upper[j]), rel=1e-5)
        # both local frames put the anchor at the same world point
        for rel, pos in ((joint.GetBody0Rel(), joint.GetLocalPos0Attr()), (joint.GetBody1Rel(), joint.GetLocalPos1Attr())):
            body = int(rel.GetTargets()[0].name.split("_")[1])
            np.testing.assert_allclose(spec.bone_com[body] + np.array(pos.Get()), spec.joint_anchor[j], atol=1e-6)

    soft = UsdGeom.Mesh(stage.GetPrimAtPath("/Robot/soft"))
    assert soft and not soft.GetPrim().HasAPI(UsdPhysics.RigidBodyAPI)
    material = UsdShade.MaterialBindingAPI(soft.GetPrim()).ComputeBoundMaterial()[0]
    shader = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("PreviewSurface")))
    assert shader.GetInput("opacity").Get() < 1.0
    assert check_compliance(path) == []


def test_usdchecker_flags_a_bad_stage(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    UsdGeom.Xform.Define(stage, "/a")
    stage.Save()
    assert check_compliance(tmp_path / "bad.usda")  # no defaultPrim, no metersPerUnit, no upAxis


def test_cli_animated_export(run_dir, tmp_path):
    from pxr import Usd, UsdGeom

    out = tmp_path / "best.usd"
    proc = subprocess.run([sys.executable, "-m", "eco.export", str(run_dir), "--generation", "1", "--rank", "0",
                           "--out", str(out), "--animate"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "animated frames" in proc.stdout
    view = RunView(run_dir)
    gen, rollout = view.generation(1), view.rollout(1)
    index = gen.ranking()[0]
    assert int(rollout["index"]) == index
    spec = gen.specs()[index]
    frames = rollout["com"].shape[0]

    stage = Usd.Stage.Open(str(out))
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == frames - 1
    assert stage.GetTimeCodesPerSecond() == pytest.approx(1.0 / float(rollout["frame_dt"]))
    assert len(_rigid_bodies(stage)) == spec.bone_count and len(_revolute_joints(stage)) == spec.joint_count
    soft = UsdGeom.Mesh(stage.GetPrimAtPath("/Robot/soft"))
    assert soft.GetPointsAttr().GetNumTimeSamples() == frames
    # the bone transforms reproduce the recorded voxel positions (the fake rollout moves bones rigidly)
    world = rollout["com"][:, None, :].astype(np.float64) + rollout["offset"].astype(np.float64)
    for b in range(spec.bone_count):
        prim = stage.GetPrimAtPath(f"/Robot/bone_{b}")
        xformable = UsdGeom.Xformable(prim)
        assert all(op.GetAttr().GetNumTimeSamples() == frames for op in xformable.GetOrderedXformOps())
        mine = spec.voxel_bone == b
        local = spec.voxel_positions[mine] - spec.bone_com[b]
        for f in (0, frames // 2, frames - 1):
            m = np.array(xformable.ComputeLocalToWorldTransform(Usd.TimeCode(f)))  # row-vector convention
            moved = local @ m[:3, :3] + m[3, :3]
            np.testing.assert_allclose(moved, world[f][mine], atol=2e-3)
    assert check_compliance(out) == []


def test_newton_imports_the_stage(spec, tmp_path):
    """Newton's USD importer needs the newton-usd-schemas package, which the dev extra installs."""
    import newton
    import newton_usd_schemas  # noqa: F401  (pip install -e ".[dev]")

    path = design_to_usd(spec, tmp_path / "robot.usd")
    builder = newton.ModelBuilder()
    builder.add_usd(str(path))
    model = builder.finalize(device="cpu")
    assert model.body_count == spec.bone_count
    types = model.joint_type.numpy()
    revolute = types == int(newton.JointType.REVOLUTE)
    assert revolute.sum() == spec.joint_count
    assert model.joint_count == spec.joint_count + 1  # plus the free joint Newton gives the floating root
    assert int(newton.JointType.FREE) in types.tolist()
    masses = np.sort(model.body_mass.numpy())
    np.testing.assert_allclose(masses, np.sort(spec.bone_mass), rtol=1e-4)
    # one DOF per revolute joint: its limits are the spec's
    dof = model.joint_qd_start.numpy()[:-1][revolute]
    np.testing.assert_allclose(model.joint_limit_lower.numpy()[dof], spec.joint_lower.min(), rtol=1e-5)
    np.testing.assert_allclose(model.joint_limit_upper.numpy()[dof], spec.joint_upper.max(), rtol=1e-5)


@pytest.mark.parametrize("args, message", [
    (["--rank", "99"], "out of range"),
    (["--generation", "7"], "not on disk"),
    (["--rank", "1", "--animate"], "--rank 0"),
])
def test_cli_refuses_bad_requests(run_dir, tmp_path, args, message):
    proc = subprocess.run([sys.executable, "-m", "eco.export", str(run_dir), "--out", str(tmp_path / "x.usd"), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_cli_refuses_a_non_run_directory(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "eco.export", str(tmp_path), "--out", str(tmp_path / "x.usd")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and "not a run directory" in proc.stderr


@pytest.mark.parametrize("out, message", [
    ("/proc/x.usda", "cannot write a file in /proc"),  # was pxr.Tf.ErrorException, a C++ report
    ("/proc/x.stl", "cannot write a file in /proc"),
    ("{run}/config.yaml/x.usda", "config.yaml is a file, not a folder"),
    ("{tmp}/a-folder.usd", "is a folder; name the file to write"),
])
def test_an_output_path_that_cannot_be_written_is_one_line_and_nothing_is_written(run_dir, tmp_path, capsys, out, message):
    from eco.viewer.export_cli import main

    (tmp_path / "a-folder.usd").mkdir()
    out = out.format(run=run_dir, tmp=tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert main([str(run_dir), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("eco export: error:") and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_usd_save_failure_is_an_os_error_naming_the_file(spec):
    with pytest.raises(OSError, match=r"cannot write /proc/x.usda: .*(No such file|Unable)"):
        design_to_usd(spec, "/proc/x.usda")
