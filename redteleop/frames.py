"""Names in a URDF's Pinocchio model: one name per frame, and the one look-up of a frame
by name that every part of redteleop uses.

A URDF may give a link and a joint the same name (SO-100's ``gripper``, Unitree Z1's
``gripperStator``): Pinocchio loads it, with two frames of that name, and then refuses to
look the name up ("Several frames match the filter") in ``getFrameId``,
``buildReducedModel`` (which adds a frame named after every locked joint) and
``appendModel``. :func:`disambiguate` renames everything but the link: a frame name in a
robot file means the link's (body) frame, as it did for every URDF without duplicates.
"""

from __future__ import annotations

from collections import Counter
from difflib import get_close_matches

import pinocchio as pin

from .errors import FrameError, RobotConfigError

#: Suffix of a renamed frame, by type (the body frame keeps the name).
_SUFFIX = {pin.FrameType.JOINT: "joint", pin.FrameType.FIXED_JOINT: "fixed_joint",
           pin.FrameType.OP_FRAME: "frame", pin.FrameType.SENSOR: "sensor", pin.FrameType.BODY: "body"}


def _free(name: str, taken: set[str]) -> str:
    k = 1
    out = name
    while out in taken:
        k += 1
        out = f"{name}{k}"
    return out


def disambiguate(model: pin.Model) -> dict[str, str]:
    """Make every frame name and every joint name of ``model`` unique, in place, before
    any reduction or combination. Where names clash, the first body (link) frame keeps
    the name; the other frames get ``NAME_joint``, ``NAME_fixed_joint``, ... and a joint
    whose name is a link's is renamed with its joint frame. Returns {old: new} for the
    renamed joints (a robot file's ``locked_joints`` may use the URDF's names)."""
    counts = Counter(f.name for f in model.frames)
    clashes = {name for name, c in counts.items() if c > 1}
    joint_names = Counter(model.names[j] for j in range(1, model.njoints))
    dup_joints = [n for n, c in joint_names.items() if c > 1]
    if dup_joints:  # the URDF parser refuses these already; say it in one line if not
        raise RobotConfigError(f"joints share a name: {sorted(dup_joints)}")
    if not clashes:
        return {}
    taken = set(counts)
    renamed: dict[str, str] = {}
    keeper: dict[str, int] = {}
    for i, f in enumerate(model.frames):  # the first body frame of each clashing name keeps it
        if f.name in clashes and f.type == pin.FrameType.BODY and f.name not in keeper:
            keeper[f.name] = i
    for name in clashes:
        keeper.setdefault(name, next(i for i, f in enumerate(model.frames) if f.name == name))
    for i in range(model.nframes):
        f = model.frames[i]
        if f.name not in clashes or keeper[f.name] == i:
            continue
        new = _free(f"{f.name}_{_SUFFIX.get(f.type, 'frame')}", taken)
        taken.add(new)
        if f.type == pin.FrameType.JOINT and model.names[f.parentJoint] == f.name:
            renamed[f.name] = new
            model.names[f.parentJoint] = new
        f.name = new
        model.frames[i] = f
    left = [n for n, c in Counter(f.name for f in model.frames).items() if c > 1]
    if left:  # pragma: no cover - every clash is renamed above
        raise RobotConfigError(f"frames share a name after renaming: {sorted(left)}")
    return renamed


def frame_id(model: pin.Model, name: str, prefix: str = "", owner: str = "") -> int:
    """The id of the frame ``prefix + name`` in ``model``: the body (link) frame when a
    link has that name, else the one frame of that name; a :class:`FrameError` naming
    ``owner`` and the closest names (:func:`close_frames`) otherwise. Every frame look-up
    by name in redteleop goes through here (robot files, log derivation, sub-tasks,
    forces, plants, viewer)."""
    full = prefix + name
    if model.existFrame(full, pin.FrameType.BODY):
        return model.getFrameId(full, pin.FrameType.BODY)
    matches = [i for i, f in enumerate(model.frames) if f.name == full]
    if len(matches) == 1:
        return matches[0]
    where = f"{owner}: " if owner else ""
    if matches:
        raise FrameError(f"{where}several frames are named {name!r} and none is a link's")
    raise FrameError(f"{where}unknown frame {name!r}; e.g. {close_frames(model, name, prefix)}")


def close_frames(model: pin.Model, name: str, prefix: str = "", count: int = 6) -> list[str]:
    """The ``count`` frame names (without ``prefix``) closest to ``name``, the closest
    first (difflib's ratio: a name one letter away comes before the rest). Only frames a
    joint moves (``parentJoint > 0``) are offered while there are any: a frame fixed to
    the base (a laser, a camera mount) cannot be a tool, and offering them by the model's
    order hid the name the user had misspelt."""
    own = [f for f in model.frames if f.name.startswith(prefix) and f.name != "universe"]
    pool = [f for f in own if f.parentJoint > 0] or own
    names = list(dict.fromkeys(f.name[len(prefix):] for f in pool))  # a raw URDF may hold a name twice
    return get_close_matches(name, names, n=count, cutoff=0.0)
