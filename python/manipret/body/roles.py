"""Semantic roles: which joint of an arbitrary skeleton is the pelvis, a hand, a knee…

The method needs to know a few joints by meaning, not by name. :func:`find_roles` finds them
from joint names with an alias table (manipret's default names, CMU and Mixamo at least);
users pass ``overrides={"left_hand": "L_Wrist", ...}`` for anything else.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from manipret.errors import SkeletonError

__all__ = ["ROLES", "REQUIRED_ROLES", "ALIASES", "find_roles", "normalize_name"]

#: Every role manipret knows, in a stable order.
ROLES: tuple[str, ...] = (
    "pelvis", "spine", "chest", "neck", "head", "head_end",
    "left_shoulder", "left_upper_arm", "left_forearm", "left_hand", "left_hand_end",
    "right_shoulder", "right_upper_arm", "right_forearm", "right_hand", "right_hand_end",
    "left_thigh", "left_shin", "left_foot", "left_toe",
    "right_thigh", "right_shin", "right_foot", "right_toe",
)  # fmt: skip

#: Roles without which retargeting cannot run.
REQUIRED_ROLES: tuple[str, ...] = (
    "pelvis", "head",
    "left_upper_arm", "left_forearm", "left_hand",
    "right_upper_arm", "right_forearm", "right_hand",
    "left_thigh", "left_shin", "left_foot",
    "right_thigh", "right_shin", "right_foot",
)  # fmt: skip

# Aliases are compared after normalize_name(); "{s}" is the side word, "{c}" its one-letter code.
_SIDED: dict[str, tuple[str, ...]] = {
    # Clavicle names first: where a rig has both "L_Collar" and "L_Shoulder", the latter is the upper arm.
    "shoulder": ("{s}clavicle", "{c}clavicle", "{s}collar", "{c}collar", "{s}shoulder", "{c}shoulder"),
    "upper_arm": ("{s}arm", "{s}upperarm", "{c}upperarm", "{c}arm", "{s}humerus", "{c}humerus", "{c}shoulderjoint", "{s}shoulder", "{c}shoulder"),
    "forearm": ("{s}forearm", "{c}forearm", "{s}lowerarm", "{c}lowerarm", "{s}elbow", "{c}elbow", "{c}radius"),
    "hand": ("{s}hand", "{c}hand", "{s}wrist", "{c}wrist"),
    "hand_end": ("{s}handend", "{c}handend", "{s}handsite", "{s}fingerbase", "{c}fingerbase", "{s}handmiddle1", "{c}handmiddle1", "{s}handindex1", "{c}handindex1", "{s}middle1", "{c}middle1"),
    "thigh": ("{s}upleg", "{c}upleg", "{s}thigh", "{c}thigh", "{s}upperleg", "{c}upperleg", "{s}hip", "{c}hip", "{c}femur"),
    "shin": ("{s}leg", "{c}leg", "{s}shin", "{c}shin", "{s}lowerleg", "{c}lowerleg", "{s}knee", "{c}knee", "{c}tibia", "{s}calf", "{c}calf"),
    "foot": ("{s}foot", "{c}foot", "{s}ankle", "{c}ankle"),
    "toe": ("{s}toebase", "{c}toebase", "{s}toe", "{c}toe", "{s}toes", "{c}toes", "{s}ball", "{c}ball"),
}  # fmt: skip

_CENTRAL: dict[str, tuple[str, ...]] = {
    "pelvis": ("hips", "hip", "pelvis", "root"),
    "spine": ("spine", "lowerback", "spine0", "abdomen", "spine01"),
    "chest": ("spine2", "spine1", "chest", "upperchest", "thorax", "spine02", "spine03"),
    "neck": ("neck", "neck1", "neck01"),
    "head": ("head",),
    "head_end": ("headend", "headtopend", "headtop", "headsite", "headtopsite"),
}

_SIDES = {"left": ("left", "l"), "right": ("right", "r")}


def _build_aliases() -> dict[str, tuple[str, ...]]:
    table = dict(_CENTRAL)
    for side, (word, code) in _SIDES.items():
        for role, pats in _SIDED.items():
            prefixed = [p.format(s=word, c=code) for p in pats]
            # The side as a suffix too: Blender "hand.L", Unreal "hand_l", "Hand_Left".
            bodies = dict.fromkeys(p[3:] for p in pats)
            suffixed = [b + word for b in bodies] + [b + code for b in bodies]
            table[f"{side}_{role}"] = tuple(dict.fromkeys(prefixed + suffixed))
    return table


#: role → accepted normalised joint names, best first.
ALIASES: dict[str, tuple[str, ...]] = _build_aliases()


def normalize_name(name: str) -> str:
    """Lower case, namespace prefix (``mixamorig:``) dropped, separators removed."""
    name = name.rsplit(":", 1)[-1]
    return re.sub(r"[^a-z0-9]", "", name.lower())


def find_roles(
    names: Sequence[str],
    overrides: Mapping[str, str] | None = None,
    *,
    required: Sequence[str] = REQUIRED_ROLES,
) -> dict[str, str]:
    """Map roles to joint names.

    Parameters
    ----------
    names : the skeleton's joint names, in order.
    overrides : ``{role: joint_name}`` given by the user; wins over the alias table.
    required : roles that must be found.

    Returns ``{role: joint_name}`` for every role found.

    Raises :class:`SkeletonError` listing every required role that was not found, and any
    override that names an unknown role or joint.
    """
    by_norm: dict[str, str] = {}
    for n in names:
        by_norm.setdefault(normalize_name(n), n)
    found: dict[str, str] = {}
    for role, joint in (overrides or {}).items():
        if role not in ALIASES:
            raise SkeletonError(
                f"role override {role!r}: unknown role; known roles: {', '.join(ROLES)}"
            )
        if joint not in names:
            raise SkeletonError(
                f"role override {role}={joint!r}: no joint of that name in the skeleton"
            )
        found[role] = joint
    # Overrides first, so that the table never hands a user-named joint to a second role.
    used = set(found.values())
    for role in ROLES:
        if role in found:
            continue
        for alias in ALIASES[role]:
            if alias in by_norm and by_norm[alias] not in used:
                found[role] = by_norm[alias]
                used.add(by_norm[alias])
                break
    found = {r: found[r] for r in ROLES if r in found}
    missing = [r for r in required if r not in found]
    if missing:
        raise SkeletonError(
            "skeleton roles not found: "
            + ", ".join(missing)
            + f" (joints: {', '.join(names)}); pass roles={{role: joint_name}} to name them"
        )
    return found
