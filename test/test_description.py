"""urdf/alpha5.urdf.xacro, expanded by xacro and loaded by pinocchio (an independent URDF parser and FK): its
forward kinematics equals reach_nnmpc.kinematics, its inertias equal the simulator's, its limits the joint table's."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from reach_nnmpc import kinematics
from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.description import DescriptionError, robot_description
from reach_nnmpc.sim.params import ArmParams

pin = pytest.importorskip("pinocchio")

LINKS = ("link_e", "link_d", "link_c", "link_b")
RX_PI = np.diag([1.0, -1.0, -1.0])


def _model(**args: str) -> tuple[object, object]:
    model = pin.buildModelFromXML(robot_description(**args))
    return model, model.createData()


def _configuration(model: object, q4: np.ndarray, jaw_m: float) -> np.ndarray:
    q = pin.neutral(model)
    for name, value in zip((*CONTROLLED_JOINTS, "axis_a"), (*q4, jaw_m), strict=True):
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def _random_poses(count: int, seed: int) -> np.ndarray:
    specs = [joint_by_name(j) for j in CONTROLLED_JOINTS]
    lo, hi = [s.position_min for s in specs], [s.position_max for s in specs]
    return np.random.default_rng(seed).uniform(lo, hi, (count, 4))


@pytest.mark.parametrize("mount", ["upright", "inverted"])
def test_forward_kinematics_of_the_description_equals_the_projects(mount: str) -> None:
    """100 random poses: every link frame and the TCP, position to 1e-9 m and orientation to 1e-9."""
    model, data = _model(mount=mount)
    frame = {name: model.getFrameId(name) for name in (*LINKS, "tcp")}
    for k, q4 in enumerate(_random_poses(100, seed=13 if mount == "upright" else 14)):
        pin.framesForwardKinematics(model, data, _configuration(model, q4, jaw_m=0.015 * (k % 7) / 6))
        links, end = kinematics.link_frames(q4, mount)
        for name, expected in zip(LINKS, links, strict=True):
            pose = data.oMf[frame[name]]
            np.testing.assert_allclose(pose.translation, expected[:3, 3], atol=1e-9, err_msg=name)
            np.testing.assert_allclose(pose.rotation, expected[:3, :3], atol=1e-9, err_msg=name)
        tcp = data.oMf[frame["tcp"]]
        np.testing.assert_allclose(tcp.translation, end[:3, 3], atol=1e-9)
        np.testing.assert_allclose(tcp.rotation, links[3][:3, :3] @ RX_PI, atol=1e-9)  # z out of the jaws


def test_tcp_of_the_description_is_the_simulators() -> None:
    from reach_nnmpc.sim.mujoco_arm import MujocoArm

    model, data = _model()
    arm = MujocoArm()
    for q4 in _random_poses(10, seed=5):
        arm.set_joint_positions(q4)
        pin.framesForwardKinematics(model, data, _configuration(model, q4, 0.0))
        np.testing.assert_allclose(data.oMf[model.getFrameId("tcp")].translation, arm.tcp_position(), atol=1e-9)


def _mujoco_link_inertia(body: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM and inertia about the COM (body frame) of a MuJoCo link body together with its buoyancy body."""
    import mujoco

    from reach_nnmpc.sim.mujoco_arm import MujocoArm

    m = MujocoArm().model
    parts = []
    for name, offset in ((body, np.zeros(3)), (f"{body}_cob", None)):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.body_iquat[b])
        rot = rot.reshape(3, 3)
        origin = np.zeros(3) if offset is not None else np.asarray(m.body_pos[b])
        parts.append((float(m.body_mass[b]), origin + m.body_ipos[b], rot @ np.diag(m.body_inertia[b]) @ rot.T))
    mass = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / mass
    tensor = sum(p[2] + p[0] * (float((p[1] - com) @ (p[1] - com)) * np.eye(3) - np.outer(p[1] - com, p[1] - com))
                 for p in parts)
    return mass, com, tensor


def test_inertias_of_the_description_equal_the_simulators() -> None:
    """Each moving link's mass, COM and inertia: the URDF (through pinocchio) = sim/params.py = the MJCF model."""
    model, _ = _model()
    params = ArmParams.nominal()
    for i, (joint, body) in enumerate(zip(CONTROLLED_JOINTS, LINKS, strict=True)):
        inertia = model.inertias[model.getJointId(joint)]
        assert inertia.mass == pytest.approx(params.link_mass[i], abs=1e-12)
        np.testing.assert_allclose(inertia.lever, params.link_com[i], atol=1e-12)
        np.testing.assert_allclose(inertia.inertia, ArmParams.inertia_tensor(params.link_inertia[i]), atol=1e-12)
        mass, com, tensor = _mujoco_link_inertia(body)
        assert mass == pytest.approx(inertia.mass, abs=1e-9)
        np.testing.assert_allclose(com, inertia.lever, atol=1e-9)
        np.testing.assert_allclose(tensor, inertia.inertia, atol=1e-9)
    assert sum(model.inertias[model.getJointId(j)].mass for j in CONTROLLED_JOINTS) == pytest.approx(1.038)


def test_base_link_carries_the_base_housing() -> None:
    params = ArmParams.nominal()
    root = ET.fromstring(robot_description())
    [base] = [link for link in root.iter("link") if link.get("name") == "base_link"]
    inertial = base.find("inertial")
    assert inertial is not None
    assert float(inertial.find("mass").get("value")) == pytest.approx(params.base_mass)  # type: ignore[union-attr]
    xyz = [float(v) for v in inertial.find("origin").get("xyz").split()]  # type: ignore[union-attr]
    np.testing.assert_allclose(xyz, params.base_com, atol=1e-12)
    element = inertial.find("inertia")
    assert element is not None
    tensor = np.array([[float(element.get(f"i{a}{b}") or element.get(f"i{b}{a}") or "nan") for b in "xyz"]
                       for a in "xyz"])
    np.testing.assert_allclose(tensor, ArmParams.inertia_tensor(params.base_inertia), atol=1e-12)


def test_limits_of_the_description_are_the_joint_tables() -> None:
    joints = {j.get("name"): j for j in ET.fromstring(robot_description()).iter("joint")}
    movable = {name for name, j in joints.items() if j.get("type") != "fixed"}
    assert movable == {spec.name for spec in ALPHA5_JOINTS}
    for spec in ALPHA5_JOINTS:
        limit = joints[spec.name].find("limit")
        assert limit is not None
        scale = 1e-3 if spec.prismatic else 1.0  # the jaws: mm in the table, m in the URDF
        assert joints[spec.name].get("type") == ("prismatic" if spec.prismatic else "revolute")
        assert float(limit.get("lower", "nan")) == pytest.approx(spec.position_min * scale, abs=1e-12)
        assert float(limit.get("upper", "nan")) == pytest.approx(spec.position_max * scale, abs=1e-12)
        assert float(limit.get("velocity", "nan")) == pytest.approx(spec.velocity_limit * scale, abs=1e-12)
        if not spec.prismatic:  # the current limit through Kt·Gr·η; the jaw force is not published
            assert float(limit.get("effort", "nan")) == pytest.approx(spec.torque_limit, abs=1e-4)


def test_prefix_and_parent_link_name_every_part() -> None:
    root = ET.fromstring(robot_description(prefix="alpha_", parent_link="bluerov_base"))
    links = {link.get("name") for link in root.iter("link")}
    assert "bluerov_base" in links
    assert all(name.startswith("alpha_") for name in links - {"bluerov_base"})
    assert {j.get("name") for j in root.iter("joint")} >= {f"alpha_{s.name}" for s in ALPHA5_JOINTS}
    [mount] = [j for j in root.iter("joint") if j.get("name") == "alpha_mount"]
    assert mount.find("parent").get("link") == "bluerov_base"  # type: ignore[union-attr]
    assert mount.find("child").get("link") == "alpha_base_link"  # type: ignore[union-attr]
    model = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"))
    assert model.nq == 5  # four revolute joints and the jaws


def test_inverted_mount_rolls_the_base_by_pi() -> None:
    root = ET.fromstring(robot_description(mount="inverted"))
    [mount] = [j for j in root.iter("joint") if j.get("name") == "mount"]
    rpy = [float(v) for v in mount.find("origin").get("rpy").split()]  # type: ignore[union-attr]
    assert rpy == pytest.approx([math.pi, 0.0, 0.0])


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"mount": "sideways"}, "mount"),
    ({"prefix": "bad prefix"}, "prefix"),
    ({"parent_link": ""}, "parent_link"),
    ({"parent_link": "base_link"}, "own base link"),
])
def test_bad_description_arguments_are_one_clear_error(kwargs: dict[str, str], words: str) -> None:
    with pytest.raises(DescriptionError, match=words):
        robot_description(**kwargs)


def test_the_macro_refuses_a_bad_mount_itself(tmp_path: object) -> None:
    """The macro checks the mount too, for descriptions that include it directly (not through our Python)."""
    import xacro

    from reach_nnmpc.description import xacro_path

    with pytest.raises(Exception, match="mount"):
        xacro.process_file(str(xacro_path()), mappings={"mount": "sideways"})
