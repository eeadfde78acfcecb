"""Semantic roles found from joint names: CMU, Mixamo, manipret's defaults, overrides, failures."""

from __future__ import annotations

from pathlib import Path

import manipret
import pytest
from manipret.body.roles import REQUIRED_ROLES, ROLES, find_roles, normalize_name

DATA = Path(__file__).resolve().parents[1] / "data"
CMU_WALK = (
    Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap" / "cmu_12_01_walk.bvh"
)

CMU_ROLES = {
    "pelvis": "Hips", "spine": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head",
    "head_end": "Head_End",
    "left_shoulder": "LeftShoulder", "left_upper_arm": "LeftArm", "left_forearm": "LeftForeArm",
    "left_hand": "LeftHand", "left_hand_end": "LeftFingerBase",
    "right_shoulder": "RightShoulder", "right_upper_arm": "RightArm",
    "right_forearm": "RightForeArm", "right_hand": "RightHand", "right_hand_end": "RightFingerBase",
    "left_thigh": "LeftUpLeg", "left_shin": "LeftLeg", "left_foot": "LeftFoot",
    "left_toe": "LeftToeBase",
    "right_thigh": "RightUpLeg", "right_shin": "RightLeg", "right_foot": "RightFoot",
    "right_toe": "RightToeBase",
}  # fmt: skip


def test_cmu_names_from_fixture():
    motion = manipret.load_bvh(DATA / "cmu_names.bvh", 0.056444)
    assert motion.skeleton.roles == CMU_ROLES
    # Joints the method has no role for stay unassigned.
    for name in ("LHipJoint", "LowerBack", "Neck1", "LThumb", "LeftHandIndex1"):
        assert name not in motion.skeleton.roles.values()


def test_cmu_names_from_the_real_file():
    if not CMU_WALK.exists():
        pytest.skip(f"the shared CMU mocap file {CMU_WALK} is not there (it is never committed)")
    motion = manipret.load_bvh(CMU_WALK, 0.056444)
    assert motion.skeleton.roles == CMU_ROLES
    sk = motion.skeleton
    # The roles point at the right places: hands left (+X) and right, head on top.
    pos = sk.forward(sk.rest_rotations(), [0.0, 0.0, 0.0])
    assert pos[sk.role("left_hand"), 0] > 0.5 > -0.5 > pos[sk.role("right_hand"), 0]
    assert pos[sk.role("head"), 1] > pos[sk.role("chest"), 1] > pos[sk.role("left_foot"), 1]


def test_mixamo_names_from_fixture():
    motion = manipret.load_bvh(DATA / "mixamo_names.bvh", 0.01)
    roles = motion.skeleton.roles
    assert roles["pelvis"] == "mixamorig:Hips"
    assert roles["chest"] == "mixamorig:Spine2"
    assert roles["head_end"] == "mixamorig:HeadTop_End"
    assert roles["left_hand"] == "mixamorig:LeftHand"
    assert roles["left_hand_end"] == "mixamorig:LeftHandIndex1"
    assert roles["right_toe"] == "mixamorig:RightToeBase"
    assert set(REQUIRED_ROLES) <= set(roles)


def test_default_names_give_the_default_roles():
    sk = manipret.Skeleton.default()
    assert find_roles(sk.names) == sk.roles


@pytest.mark.parametrize(
    ("style", "names"),
    [
        ("unreal", ["pelvis", "spine_01", "spine_02", "neck_01", "head", "clavicle_l", "upperarm_l", "lowerarm_l", "hand_l", "clavicle_r", "upperarm_r", "lowerarm_r", "hand_r", "thigh_l", "calf_l", "foot_l", "ball_l", "thigh_r", "calf_r", "foot_r", "ball_r"]),
        ("blender", ["Hips", "Spine", "Chest", "Neck", "Head", "Shoulder.L", "UpperArm.L", "LowerArm.L", "Hand.L", "Shoulder.R", "UpperArm.R", "LowerArm.R", "Hand.R", "UpperLeg.L", "LowerLeg.L", "Foot.L", "Toes.L", "UpperLeg.R", "LowerLeg.R", "Foot.R", "Toes.R"]),
        ("collar", ["Pelvis", "L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle", "Spine", "Chest", "Neck", "Head", "L_Collar", "L_Shoulder", "L_Elbow", "L_Wrist", "R_Collar", "R_Shoulder", "R_Elbow", "R_Wrist"]),
    ],
)  # fmt: skip
def test_other_naming_styles(style, names):
    roles = find_roles(names)
    assert set(REQUIRED_ROLES) <= set(roles), style
    assert len(set(roles.values())) == len(roles), "a joint plays two roles"
    assert normalize_name(roles["left_hand"]).startswith(("hand", "lhand", "lwrist"))
    if style == "collar":
        assert roles["left_shoulder"] == "L_Collar" and roles["left_upper_arm"] == "L_Shoulder"
        assert roles["left_foot"] == "L_Ankle" and roles["right_thigh"] == "R_Hip"


def test_overrides_win_and_take_the_joint_away_from_other_roles():
    names = [n for n in CMU_ROLES.values() if n != "Head_End"] + ["LHipJoint", "LThumb"]
    roles = find_roles(names, {"left_hand": "LeftFingerBase", "left_thigh": "LHipJoint"})
    assert roles["left_hand"] == "LeftFingerBase" and roles["left_thigh"] == "LHipJoint"
    assert roles.get("left_hand_end") != "LeftFingerBase"
    assert "LeftHand" not in roles.values()  # not handed to another role either
    assert list(roles) == [r for r in ROLES if r in roles]  # stable order


def test_overrides_through_load_bvh():
    motion = manipret.load_bvh(
        DATA / "cmu_names.bvh", 0.056444, roles={"spine": "LowerBack", "head_end": "Head_End"}
    )
    assert motion.skeleton.roles["spine"] == "LowerBack"
    assert motion.skeleton.roles["chest"] == "Spine1"


def test_missing_roles_are_listed():
    with pytest.raises(manipret.SkeletonError) as info:
        find_roles(["Hips", "Spine", "Head", "LeftUpLeg", "LeftLeg", "LeftFoot"])
    msg = str(info.value)
    for role in ("left_hand", "right_hand", "left_forearm", "right_thigh", "right_foot"):
        assert role in msg
    assert "pelvis" not in msg.split("(joints")[0]
    assert "roles={" in msg


def test_load_bvh_names_the_file_when_roles_are_missing():
    path = DATA / "mixed.bvh"
    with pytest.raises(
        manipret.SkeletonError, match=r"mixed\.bvh: skeleton roles not found: "
    ) as info:
        manipret.load_bvh(path, 0.01)
    assert "left_hand" in str(info.value) and isinstance(info.value, ValueError)
    # Naming the joints makes it load.
    roles = {"left_hand": "arm", "right_hand": "neck"}
    with pytest.raises(manipret.SkeletonError, match="left_forearm"):
        manipret.load_bvh(path, 0.01, roles=roles)
    motion = manipret.load_bvh(path, 0.01, roles={"pelvis": "pelvis"}, require_roles=False)
    assert motion.skeleton.roles["pelvis"] == "pelvis"


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"left_paw": "Hips"}, "unknown role"),
        ({"left_hand": "NoSuchJoint"}, "no joint of that name"),
    ],
)
def test_bad_overrides(overrides, fragment):
    with pytest.raises(manipret.SkeletonError, match=fragment):
        find_roles(list(CMU_ROLES.values()), overrides)


def test_role_limits_on_a_loaded_humanoid():
    motion = manipret.load_bvh(DATA / "cmu_names.bvh", 0.056444)
    sk = motion.skeleton.with_role_limits()
    default = manipret.Skeleton.default()
    for role in ("left_forearm", "right_shin", "chest", "head"):
        j, d = sk.role(role), default.role(role)
        assert (sk.lower[j] == default.lower[d]).all() and (sk.upper[j] == default.upper[d]).all()
    free = sk.index("LHipJoint")  # no role: unchanged
    assert (sk.lower[free] == motion.skeleton.lower[free]).all()
    assert sk.names == motion.skeleton.names and sk.roles == motion.skeleton.roles
