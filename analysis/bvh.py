"""BVH motion files: the parser and forward kinematics, in numpy, vectorised over frames.

A BVH file is a skeleton (`HIERARCHY`: joints with an `OFFSET` from their parent, `CHANNELS`
and `End Site`s) and a table of channel values (`MOTION`: `Frames:`, `Frame Time:`, one row of
every channel a frame). What this module reads:

- every joint's own channel list, in its own order and count (3 rotations, or 6 with the
  positions, or any subset); the values of a row are taken joint by joint in file order;
- rotations are intrinsic, in the order of the joint's channels, in degrees: `CHANNELS 3
  Zrotation Xrotation Yrotation` is R = Rz(a) Rx(b) Ry(c), each about the axes already turned;
- a joint's local translation is its `OFFSET`, with each axis that has a position channel
  replaced by that channel's value (the root's position, for the usual root of 6 channels);
- an `End Site` becomes a joint of no channels named `<parent>_End` (e.g. `lFoot_End`, the
  toe end of the Poser-style skeleton; `LeftToeBase_End` on the CMU/cgspeed one).

Positions come out in the file's own units and axes (BVH is Y-up); `y_up_to_z_up` turns them
to the project's z-up frame by the cyclic permutation X = z_bvh, Y = x_bvh, Z = y_bvh (right
handed kept; a subject facing BVH's +z faces +x). Bad files raise `BvhError` with one line
that names the file and the problem.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Dict, Iterable, Optional, Tuple

import numpy as np

END_SITE_SUFFIX = "_End"
_AXES = "XYZ"


class BvhError(ValueError):
    """A BVH file that cannot be used; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH skeleton.

    Attributes:
        name: the joint's name (`<parent>_End` for an end site).
        parent: index of the parent joint in `BvhMotion.joints`, -1 for the root.
        offset: (3,) translation from the parent, in the file's units and axes.
        channels: the joint's channel names in file order (e.g. `Zrotation`).
        first_channel: column of its first channel in `BvhMotion.values`.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: Tuple[str, ...]
    first_channel: int

    @property
    def is_end_site(self) -> bool:
        return self.name.endswith(END_SITE_SUFFIX) and not self.channels


@dataclasses.dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file.

    Attributes:
        joints: the joints, parents before their children (file order).
        frame_time_s: the `Frame Time` [s], > 0.
        values: (F, C) channel values, one row a frame (degrees and file units).
        source: the file it came from.
    """

    joints: Tuple[BvhJoint, ...]
    frame_time_s: float
    values: np.ndarray
    source: str = ""

    @property
    def frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def times(self) -> np.ndarray:
        """(F,) frame times [s] from 0, frame k at k * frame_time_s."""
        return np.arange(self.frames) * self.frame_time_s

    @property
    def names(self) -> Tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        """Index of the joint `name`; BvhError naming the file if there is none."""
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise BvhError(f"{self.source}: no joint {name!r} in the skeleton")


def read_bvh(path) -> BvhMotion:
    """Reads and parses a BVH file (`parse_bvh`); BvhError if it cannot be read."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except FileNotFoundError:
        raise BvhError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise BvhError(f"{path}: cannot read as BVH text ({' '.join(str(e).split())})") from None
    return parse_bvh(text, str(path))


def _number(token: str, source: str, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise BvhError(f"{source}: {what}: not a number: {token!r}") from None
    if not np.isfinite(value):
        raise BvhError(f"{source}: {what}: not finite: {token!r}")
    return value


def parse_bvh(text: str, source: str = "<bvh>") -> BvhMotion:
    """Parses the text of a BVH file.

    Args:
        text: the whole file.
        source: its name, for the messages.

    Returns:
        The BvhMotion.

    Raises:
        BvhError: not a BVH (no `HIERARCHY`), a malformed hierarchy, unknown channels, a
            missing or non-positive frame time, fewer or more rows or values than declared,
            non-numeric or non-finite values.
    """
    parts = re.split(r"^[ \t]*MOTION[ \t]*\r?$", text, maxsplit=1, flags=re.MULTILINE)
    head, motion = parts[0], parts[1] if len(parts) == 2 else ""
    sep = len(parts) == 2
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise BvhError(f"{source}: not a BVH file (it does not start with HIERARCHY)")
    if not sep:
        raise BvhError(f"{source}: no MOTION section (truncated BVH?)")
    joints = []
    names = set()
    stack = []  # indices of the open joints
    pending = None  # (name, parent) of a joint whose '{' is next
    n_channels = 0
    i = 1
    while i < len(tokens):
        key = tokens[i]
        if key in ("ROOT", "JOINT", "End"):
            if i + 1 >= len(tokens):
                raise BvhError(f"{source}: hierarchy ends after {key}")
            if key == "ROOT" and (stack or joints):
                raise BvhError(f"{source}: more than one ROOT (only one skeleton is supported)")
            if key != "ROOT" and not stack:
                raise BvhError(f"{source}: {key} {tokens[i + 1]} outside any joint")
            parent = stack[-1] if stack else -1
            name = joints[parent]["name"] + END_SITE_SUFFIX if key == "End" else tokens[i + 1]
            if name in names:
                raise BvhError(f"{source}: joint {name!r} defined twice")
            pending = (name, parent)
            i += 2
        elif key == "{":
            if pending is None:
                raise BvhError(f"{source}: '{{' without a joint before it")
            names.add(pending[0])
            joints.append({"name": pending[0], "parent": pending[1], "offset": None, "channels": (),
                           "first": n_channels})
            stack.append(len(joints) - 1)
            pending = None
            i += 1
        elif key == "}":
            if not stack:
                raise BvhError(f"{source}: unbalanced '}}' in the hierarchy")
            stack.pop()
            i += 1
        elif key == "OFFSET":
            if not stack or i + 3 >= len(tokens):
                raise BvhError(f"{source}: OFFSET outside a joint or short")
            joints[stack[-1]]["offset"] = np.array(
                [_number(v, source, f"OFFSET of {joints[stack[-1]]['name']}") for v in tokens[i + 1:i + 4]])
            i += 4
        elif key == "CHANNELS":
            if not stack or i + 1 >= len(tokens):
                raise BvhError(f"{source}: CHANNELS outside a joint")
            joint = joints[stack[-1]]
            try:
                count = int(tokens[i + 1])
            except ValueError:
                raise BvhError(f"{source}: CHANNELS of {joint['name']}: not a count: {tokens[i + 1]!r}") from None
            channels = tuple(tokens[i + 2:i + 2 + count])
            bad = [c for c in channels if len(c) != 9 or c[0] not in _AXES or c[1:] not in ("rotation", "position")]
            if len(channels) != count or bad:
                raise BvhError(f"{source}: CHANNELS of {joint['name']}: unknown channel "
                               f"{(bad or ['(too few)'])[0]!r}")
            joint["channels"] = channels
            joint["first"] = n_channels
            n_channels += count
            i += 2 + count
        else:
            raise BvhError(f"{source}: unexpected {key!r} in the hierarchy")
    if stack or pending is not None:
        raise BvhError(f"{source}: unbalanced braces in the hierarchy")
    if not joints:
        raise BvhError(f"{source}: the hierarchy has no joints")
    for joint in joints:
        if joint["offset"] is None:
            raise BvhError(f"{source}: joint {joint['name']!r} has no OFFSET")

    lines = motion.split("\n")
    frames = frame_time = None
    row = 0
    while row < len(lines) and (frames is None or frame_time is None):
        line = lines[row].strip()
        row += 1
        if not line:
            continue
        key, colon, value = line.partition(":")
        if not colon:
            break
        if key.strip() == "Frames":
            try:
                frames = int(value)
            except ValueError:
                raise BvhError(f"{source}: Frames: not a count: {value.strip()!r}") from None
        elif " ".join(key.split()) == "Frame Time":
            frame_time = _number(value.strip(), source, "Frame Time")
        else:
            break
    if frames is None or frame_time is None:
        raise BvhError(f"{source}: MOTION needs 'Frames:' and 'Frame Time:'")
    if frames < 1:
        raise BvhError(f"{source}: Frames: {frames}, needs at least one frame")
    if not frame_time > 0:
        raise BvhError(f"{source}: Frame Time {frame_time:g} s: time must increase (a positive frame time)")
    rows = [line for line in lines[row:] if line.strip()]
    if len(rows) != frames:
        raise BvhError(f"{source}: {len(rows)} motion rows, Frames says {frames} (truncated file?)")
    counts = np.fromiter((len(r.split()) for r in rows), dtype=int, count=len(rows))
    short = np.flatnonzero(counts != n_channels)
    if short.size:
        raise BvhError(f"{source}: motion row {short[0] + 1} has {counts[short[0]]} values, "
                       f"the hierarchy has {n_channels} channels")
    try:
        values = np.array(" ".join(rows).split(), dtype=float).reshape(frames, n_channels)
    except ValueError:
        raise BvhError(f"{source}: a motion value is not a number") from None
    if not np.all(np.isfinite(values)):
        bad_row = int(np.argmax(~np.all(np.isfinite(values), axis=1)))
        raise BvhError(f"{source}: non-finite motion value in row {bad_row + 1}")
    return BvhMotion(
        joints=tuple(BvhJoint(j["name"], j["parent"], j["offset"], j["channels"], j["first"]) for j in joints),
        frame_time_s=float(frame_time),
        values=values,
        source=source,
    )


def axis_rotations(axis: str, angles_rad: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about `axis` ('X', 'Y' or 'Z') by `angles_rad` (F,)."""
    c, s = np.cos(angles_rad), np.sin(angles_rad)
    out = np.zeros(angles_rad.shape + (3, 3))
    a = _AXES.index(axis)
    b, d = (a + 1) % 3, (a + 2) % 3
    out[..., a, a] = 1.0
    out[..., b, b] = c
    out[..., d, d] = c
    out[..., b, d] = -s
    out[..., d, b] = s
    return out


def local_transforms(motion: BvhMotion, index: int) -> Tuple[np.ndarray, np.ndarray]:
    """A joint's transform in its parent's frame, every frame.

    Returns:
        (R, p): (F, 3, 3) rotations (intrinsic, in channel order) and (F, 3) translations
        (the OFFSET, axes with a position channel replaced by it), file units.
    """
    joint = motion.joints[index]
    frames = motion.frames
    p = np.tile(joint.offset, (frames, 1))
    rotation = None
    for k, channel in enumerate(joint.channels):
        column = motion.values[:, joint.first_channel + k]
        axis = channel[0]
        if channel.endswith("position"):
            p[:, _AXES.index(axis)] = column
        else:
            step = axis_rotations(axis, np.radians(column))
            rotation = step if rotation is None else rotation @ step
    if rotation is None:
        rotation = np.broadcast_to(np.eye(3), (frames, 3, 3))
    return rotation, p


def forward_kinematics(motion: BvhMotion, names: Optional[Iterable[str]] = None
                       ) -> Tuple[Dict[str, np.ndarray], Dict[str, np.ndarray]]:
    """World positions and orientations of joints, every frame, in the file's units and axes.

    Args:
        motion: the parsed file.
        names: the joints wanted (their ancestors are computed on the way); None for all.

    Returns:
        (positions, rotations): name -> (F, 3) position and name -> (F, 3, 3) rotation (the
        joint's frame in the world: its columns are the joint's axes).

    Raises:
        BvhError: a name that is not a joint of the file.
    """
    if names is None:
        wanted = set(range(len(motion.joints)))
    else:
        wanted = set()
        for name in names:
            i = motion.index(name)
            while i >= 0 and i not in wanted:
                wanted.add(i)
                i = motion.joints[i].parent
    world_r: Dict[int, np.ndarray] = {}
    world_p: Dict[int, np.ndarray] = {}
    for i in sorted(wanted):  # file order: parents first
        rotation, p = local_transforms(motion, i)
        parent = motion.joints[i].parent
        if parent < 0:
            world_r[i], world_p[i] = rotation, p
        else:
            world_p[i] = world_p[parent] + np.einsum("fij,fj->fi", world_r[parent], p)
            world_r[i] = world_r[parent] @ rotation
    positions = {motion.joints[i].name: world_p[i] for i in sorted(wanted)}
    rotations = {motion.joints[i].name: np.asarray(world_r[i]) for i in sorted(wanted)}
    return positions, rotations


def y_up_to_z_up(v: np.ndarray) -> np.ndarray:
    """BVH's Y-up vectors (..., 3) in the project's z-up frame: X = z_bvh, Y = x_bvh, Z = y_bvh
    (a cyclic permutation: right-handed stays right-handed)."""
    v = np.asarray(v)
    return v[..., [2, 0, 1]]
