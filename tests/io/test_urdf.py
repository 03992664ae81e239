"""The URDF reader against PyBullet itself, and its refusals."""

from __future__ import annotations

import math
from pathlib import Path

import pybullet_data
import pytest

from lfdpipe.errors import InputError
from lfdpipe.io.urdf import read_urdf
from lfdpipe.sim._bullet import bullet_client, pb

DATA = Path(pybullet_data.getDataPath())
#: arms, a branched tree (r2d2, racecar: continuous joints with and without limits),
#: a file with blanks before its XML declaration and a sloppy number (biped2d), and one
#: with a NUL after the root (humanoid)
URDFS = [
    "franka_panda/panda.urdf",
    "kuka_iiwa/model.urdf",
    "xarm/xarm6_robot.urdf",
    "r2d2.urdf",
    "racecar/racecar_differential.urdf",
    "biped/biped2d_pybullet.urdf",
    "humanoid/humanoid.urdf",
]


def _pybullet_view(path: Path) -> tuple[list[str], list[tuple[str, float, float]]]:
    with bullet_client() as cid:
        body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
        links, joints = [], []
        for j in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, j, physicsClientId=cid)
            links.append(info[12].decode())
            if info[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                lo, hi = float(info[8]), float(info[9])
                ok = lo < hi
                joints.append((info[1].decode(), lo if ok else -math.inf, hi if ok else math.inf))
    return links, joints


@pytest.mark.parametrize("name", URDFS)
def test_links_and_movable_joints_come_as_pybullet_numbers_them(name: str) -> None:
    links, joints = _pybullet_view(DATA / name)
    urdf = read_urdf(DATA / name)
    assert list(urdf.links) == links
    assert [(j.name, j.lower, j.upper) for j in urdf.joints] == joints
    assert joints  # every one of these robots moves


def test_units_follow_the_joint_kind() -> None:
    joints = {j.name: j for j in read_urdf(DATA / "franka_panda/panda.urdf").joints}
    assert joints["panda_joint1"].unit == "rad"
    assert joints["panda_finger_joint1"].unit == "m"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<html/>", r"not a URDF \(the root element is <html>, not <robot>\)"),
        ("robot = 1", r"not a URDF \(not XML: "),
        ('<robot name="r"><link name="a"/><joint name="j" type="fixed"><parent link="a"/>'
         "</joint></robot>", r"joint 'j' needs <parent link=\.\.\.> and <child link=\.\.\.>"),
        ('<robot name="r"><link name="a"/><link name="b"/></robot>',
         r"expected one root link, found 2"),
        ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
         '<joint name="j" type="fixed"><parent link="a"/><child link="c"/></joint>'
         '<joint name="k" type="fixed"><parent link="b"/><child link="c"/></joint></robot>',
         r"link 'c' is the child of two joints"),
    ],
)  # fmt: skip
def test_what_is_not_a_robot_tree_is_refused_naming_the_file(
    tmp_path: Path, text: str, message: str
) -> None:
    p = tmp_path / "r.urdf"
    p.write_text(text)
    with pytest.raises(InputError, match=rf"^{p}: {message}"):
        read_urdf(p)
