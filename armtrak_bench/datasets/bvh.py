"""A BVH (Biovision hierarchy) reader: skeleton, motion, and per-frame world poses of every joint.

What it accepts, and why:

- Any channel order per joint, and any subset of the six channels on any joint (the Bandai Namco
  files carry six channels on every joint; the CMU files only on the root). The rotation order of
  a joint is the order of its rotation channels as listed: for ``Zrotation Xrotation Yrotation``
  the local rotation is Rz(z) Rx(x) Ry(y) (intrinsic, the BVH convention).
- Position channels: the format does not say whether they add to the OFFSET or replace it, and
  the shared files use both. The default, ``position_mode='root_adds'``, adds them on the root
  (the CMU/iClone files write a root OFFSET of 105 cm and a per-frame displacement of a few cm:
  adding puts the feet on the floor, replacing sinks them 1 m below it) and lets them replace the
  OFFSET on every other joint (the Bandai files write six channels on every joint and put the bone
  itself in the position channels, about equal to the OFFSET: adding would double every bone).
  ``'add'`` and ``'replace'`` force one rule for all joints.
- End Sites become joints named ``<parent>_end`` with no channels.
- Units are not part of the format: :func:`world_poses` takes a ``scale`` (metres per file unit).

Every problem raises :class:`~armtrak_bench.errors.DataError` naming the file, the line and the
field, with a fix; never a bare numpy error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import DataError
from armtrak_bench.datasets.files import file_problem

POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
ROTATION_CHANNELS = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
KNOWN_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BvhJoint:
    """One joint (or end site) of the hierarchy."""

    name: str
    parent: int
    """Index of the parent joint, -1 for the root."""
    offset: np.ndarray
    """(3,) translation from the parent in the parent's frame, file units."""
    channels: tuple[str, ...]
    """Channel names in file order, normalised to e.g. 'Zrotation'."""
    first_channel: int
    """Column of this joint's first channel in the motion table."""
    end_site: bool = False

    @property
    def rotation_order(self) -> str:
        """Intrinsic axis order of the rotation channels, e.g. 'ZXY' ('' when none)."""
        return "".join(ROTATION_CHANNELS[c.lower()] for c in self.channels
                       if c.lower() in ROTATION_CHANNELS)


@dataclass(frozen=True)
class BvhFile:
    """A parsed BVH file: the hierarchy and the raw motion table."""

    path: str
    joints: tuple[BvhJoint, ...]
    frame_time: float
    """Seconds per frame as written in the header (the manifest may override it)."""
    motion: np.ndarray
    """(F, C) channel values, file units and degrees."""

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        """Index of a joint by exact name; a DataError listing the names when absent."""
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        shown = ", ".join(j.name for j in self.joints if not j.end_site)
        raise DataError(self.path, "joint", f"has no joint named '{name}' (joints: {shown})",
                        "name a joint of this skeleton (the manifest's left_arm_joints column or the "
                        "loader's joint options)")


@dataclass(frozen=True)
class BvhPoses:
    """World poses of every joint for every frame."""

    names: tuple[str, ...]
    positions: np.ndarray
    """(F, J, 3) joint origins in the file's world frame, metres (after ``scale``)."""
    rotations: np.ndarray
    """(F, J, 3, 3) world-from-joint rotation matrices."""

    def index(self, name: str) -> int:
        return self.names.index(name)


MAX_CHANNELS_PER_JOINT = 6
"""A joint has at most the three position and the three rotation channels."""
MAX_ABS_VALUE = 1e7
"""Largest |OFFSET| or motion value accepted, file units or degrees (1e7 cm = 100 km; 1e7 deg =
27778 turns): beyond, double differentiation of the synthesised IMU overflows to inf."""
PLAUSIBLE_FRAME_TIME_S = (1e-5, 60.0)
"""Frame Time values a capture can have (100 kHz to one frame a minute)."""
MAX_POSE_BYTES = 4e9
"""world_poses refuses skeletons x frames whose pose arrays would exceed this."""


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages that point at the line."""

    def __init__(self, path: str, lines: list[str], first_line: int = 1):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, line in enumerate(lines, start=first_line):
            for token in line.split():
                self.items.append((token, number))
        self.pos = 0

    def peek(self) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 0
            raise DataError(f"{self.path}:{last}", "HIERARCHY", "the file ends inside the hierarchy",
                            "the file is truncated: re-export it or restore the missing braces/MOTION")
        return self.items[self.pos]

    def next(self) -> tuple[str, int]:
        item = self.peek()
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        token, line = self.next()
        if token.upper() != word.upper():
            raise DataError(f"{self.path}:{line}", word, f"expected '{word}', found '{token}'",
                            "fix the hierarchy syntax at this line (see the BVH format)")
        return line

    def number(self, field: str) -> float:
        token, line = self.next()
        try:
            value = float(token)
        except ValueError:
            raise DataError(f"{self.path}:{line}", field, f"'{token}' is not a number",
                            "write the value as a decimal number") from None
        if not np.isfinite(value):
            raise DataError(f"{self.path}:{line}", field, f"'{token}' is not finite",
                            "write a finite decimal number")
        if abs(value) > MAX_ABS_VALUE:
            raise DataError(f"{self.path}:{line}", field, f"'{token}' is implausibly large (limit {MAX_ABS_VALUE:g})",
                            "check the units and the export; an OFFSET is a bone, in cm, m or inches")
        return value


def _open_joint(tok: _Tokens, joints: list, seen: dict[str, int], parent: int, name: str, name_line: int,
                n_channels: int, end_site: bool) -> BvhJoint:
    """Read '{', OFFSET and CHANNELS of one joint (its children are read by _parse_hierarchy)."""
    if not end_site:
        keyword = "ROOT" if parent < 0 else "JOINT"
        if name in ("{", "}"):
            raise DataError(f"{tok.path}:{name_line}", keyword, f"the joint has no name (found '{name}')",
                            f"write '{keyword} name' before the joint's '{{'")
        if name in seen:
            raise DataError(f"{tok.path}:{name_line}", keyword, f"joint name '{name}' is used twice (first on "
                            f"line {seen[name]})", "give every joint its own name (the loader finds joints by name)")
    seen.setdefault(name, name_line)
    tok.expect("{")
    tok.expect("OFFSET")
    offset = np.array([tok.number("OFFSET") for _ in range(3)])
    channels: tuple[str, ...] = ()
    token, line = tok.peek()
    if token.upper() == "CHANNELS":
        if end_site:
            raise DataError(f"{tok.path}:{line}", "CHANNELS", "an End Site has no channels",
                            "remove the CHANNELS line from the End Site (or make it a JOINT)")
        tok.next()
        count_tok, line = tok.next()
        if not (count_tok.isascii() and count_tok.isdigit()):
            raise DataError(f"{tok.path}:{line}", "CHANNELS", f"count '{count_tok}' is not an integer",
                            "write 'CHANNELS n name1 ... namen'")
        if int(count_tok) > MAX_CHANNELS_PER_JOINT:
            raise DataError(f"{tok.path}:{line}", "CHANNELS", f"count {count_tok} on joint '{name}' is more "
                            f"than {MAX_CHANNELS_PER_JOINT}", "a joint has at most Xposition Yposition "
                            "Zposition Xrotation Yrotation Zrotation")
        found = []
        for _ in range(int(count_tok)):
            ch, ch_line = tok.next()
            if ch.lower() not in POSITION_CHANNELS and ch.lower() not in ROTATION_CHANNELS:
                raise DataError(f"{tok.path}:{ch_line}", "CHANNELS",
                                f"unknown channel '{ch}' on joint '{name}'",
                                f"use only {', '.join(KNOWN_CHANNELS)} (or convert the file)")
            found.append(ch[0].upper() + ch[1:].lower())
        if len(set(c.lower() for c in found)) != len(found):
            raise DataError(f"{tok.path}:{line}", "CHANNELS", f"joint '{name}' repeats a channel",
                            "list each channel at most once per joint")
        channels = tuple(found)
    return BvhJoint(name=name, parent=parent, offset=offset, channels=channels,
                    first_channel=n_channels, end_site=end_site)


def _parse_hierarchy(tok: _Tokens, root: str, root_line: int) -> tuple[list[BvhJoint], int]:
    """The joints in file (depth-first) order and the channel count, with an explicit stack:
    a chain thousands of joints deep is read like any other (recursion would overflow)."""
    joints: list[BvhJoint] = []
    seen: dict[str, int] = {}
    joints.append(_open_joint(tok, joints, seen, -1, root, root_line, 0, end_site=False))
    n_channels = len(joints[0].channels)
    stack = [0]
    while stack:
        index = stack[-1]
        joint = joints[index]
        token, line = tok.next()
        upper = token.upper()
        if upper == "}":
            stack.pop()
            continue
        if joint.end_site:
            raise DataError(f"{tok.path}:{line}", "End Site", f"unexpected '{token}' inside the End Site of "
                            f"'{joints[joint.parent].name}'", "an End Site holds only an OFFSET and a closing '}'")
        if upper == "JOINT":
            child, child_line = tok.next()
            new = _open_joint(tok, joints, seen, index, child, child_line, n_channels, end_site=False)
        elif upper == "END":
            tok.expect("Site")
            name = f"{joint.name}_end"
            while name in seen:  # an End Site never takes the name of a real joint
                name += "_"
            new = _open_joint(tok, joints, seen, index, name, line, n_channels, end_site=True)
        else:
            raise DataError(f"{tok.path}:{line}", "HIERARCHY",
                            f"unexpected '{token}' inside joint '{joint.name}'",
                            "a joint holds OFFSET, CHANNELS, JOINT, End Site and a closing '}'")
        joints.append(new)
        n_channels += len(new.channels)
        stack.append(len(joints) - 1)
    return joints, n_channels


def read_bvh(path: str | Path) -> BvhFile:
    """Parse a BVH file. Raises DataError (file:line, field, fix) on anything malformed."""
    path = Path(path)
    where = str(path)
    bad = file_problem(path, "check the path (and ARMTRAK_DATA for shared data)")
    if bad is not None:
        raise DataError(where, "file", *bad)
    try:
        # utf-8-sig: a byte-order mark before HIERARCHY is dropped, not taken for text.
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError as exc:
        raise DataError(where, "file", f"is not text ({exc.reason} at byte {exc.start})",
                        "give a plain-text BVH file") from None
    except OSError as exc:
        raise DataError(where, "file", f"cannot be read ({exc.strerror or exc})", "check the file's permissions") from None
    lines = text.splitlines()
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if not lines or not lines[0].strip().upper().startswith("HIERARCHY"):
        raise DataError(f"{where}:1", "HIERARCHY", "the file does not start with HIERARCHY",
                        "give a BVH file (it starts with HIERARCHY, then ROOT)")
    if motion_at is None:
        raise DataError(where, "MOTION", "the file has no MOTION section",
                        "the file is truncated or not a BVH file: re-export it")
    tok = _Tokens(where, lines[1:motion_at], first_line=2)  # line numbers of the whole file
    tok.expect("ROOT")
    root, root_line = tok.next()
    joints, n_channels = _parse_hierarchy(tok, root, root_line)
    if tok.pos != len(tok.items):
        token, line = tok.items[tok.pos]
        raise DataError(f"{where}:{line}", "HIERARCHY", f"unexpected '{token}' after the root joint",
                        "one ROOT per file is supported; remove the extra text")
    if n_channels == 0:
        raise DataError(where, "CHANNELS", "no joint has a channel: the file holds no motion",
                        "export the clip with its channels (CHANNELS n ... on the joints)")
    frame_time, n_frames, data_start = _motion_header(where, lines, motion_at)
    motion = _motion_table(where, lines, data_start, n_frames, n_channels)
    return BvhFile(path=where, joints=tuple(joints), frame_time=frame_time, motion=motion)


def _motion_header(where: str, lines: list[str], motion_at: int) -> tuple[float, int, int]:
    values, at = {}, {}
    i = motion_at + 1
    for key in ("frames", "frame time"):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines) or ":" not in lines[i] or lines[i].split(":")[0].strip().lower() != key:
            raise DataError(f"{where}:{i + 1}", key.title(), f"expected '{key.title()}: ...'",
                            "write 'Frames: N' and 'Frame Time: seconds' after MOTION")
        raw = lines[i].split(":", 1)[1].strip()
        try:
            values[key] = float(raw)
        except ValueError:
            raise DataError(f"{where}:{i + 1}", key.title(), f"'{raw[:40]}' is not a number",
                            "write a number after the colon") from None
        at[key] = i + 1
        i += 1
    n_frames = values["frames"]
    if not (np.isfinite(n_frames) and n_frames == int(n_frames) and n_frames >= 1):
        raise DataError(f"{where}:{at['frames']}", "Frames", f"{n_frames!r} is not a positive integer",
                        "write the number of frames")
    frame_time = values["frame time"]
    lo, hi = PLAUSIBLE_FRAME_TIME_S
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise DataError(f"{where}:{at['frame time']}", "Frame Time", f"{frame_time!r} is not a positive finite number",
                        "write seconds per frame, e.g. 0.0083333 for 120 fps")
    if not lo <= frame_time <= hi:
        raise DataError(f"{where}:{at['frame time']}", "Frame Time", f"{frame_time!r} s is not a capture's frame "
                        f"time ({lo:g} s - {hi:g} s)", "write seconds per frame, e.g. 0.0083333 for 120 fps "
                        "(not frames per second, not milliseconds)")
    return frame_time, int(n_frames), i


def _motion_table(where: str, lines: list[str], start: int, n_frames: int, n_channels: int) -> np.ndarray:
    rows = [(k, line) for k, line in enumerate(lines[start:], start=start) if line.strip()]
    if len(rows) < n_frames:
        raise DataError(where, "MOTION", f"has {len(rows)} frame lines, the header says Frames: {n_frames}",
                        "the file is truncated: re-export it, or correct the Frames count")
    if len(rows) > n_frames:
        raise DataError(f"{where}:{rows[n_frames][0] + 1}", "MOTION", f"has {len(rows)} frame lines, the header "
                        f"says Frames: {n_frames}", "correct the Frames count (or remove the text after the last frame)")
    flat = " ".join(line for _, line in rows).split()
    if len(flat) != n_frames * n_channels:
        for k, line in rows:  # find the first bad line only on the error path
            if len(line.split()) != n_channels:
                raise DataError(f"{where}:{k + 1}", "MOTION",
                                f"frame line has {len(line.split())} values, the hierarchy declares "
                                f"{n_channels} channels", "give one value per channel on every frame line")
    try:
        table = np.array(flat, dtype=float).reshape(n_frames, n_channels)
    except ValueError:
        for k, line in rows:
            try:
                [float(v) for v in line.split()]
            except ValueError:
                raise DataError(f"{where}:{k + 1}", "MOTION", "frame line holds a value that is not a number",
                                "write decimal numbers only") from None
        raise
    if not np.all(np.isfinite(table)):
        k = rows[int(np.flatnonzero(~np.isfinite(table).all(axis=1))[0])][0]
        raise DataError(f"{where}:{k + 1}", "MOTION", "frame line holds NaN or inf",
                        "interpolate or drop the bad frames before loading")
    if np.any(np.abs(table) > MAX_ABS_VALUE):
        k = rows[int(np.flatnonzero((np.abs(table) > MAX_ABS_VALUE).any(axis=1))[0])][0]
        raise DataError(f"{where}:{k + 1}", "MOTION", f"frame line holds a value beyond {MAX_ABS_VALUE:g}",
                        "check the export (positions in file units, angles in degrees)")
    return table


POSITION_MODES = ("root_adds", "add", "replace")


def local_transforms(bvh: BvhFile, position_mode: str = "root_adds",
                     subset: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and joint: translation from the parent (F, J, 3, file units) and rotation (F, J, 3, 3).

    ``subset`` (joint indices) computes only those joints; the others are left as NaN.
    """
    if position_mode not in POSITION_MODES:
        raise DataError(bvh.path, "position_mode", f"'{position_mode}' is not a known mode",
                        f"use one of {', '.join(POSITION_MODES)}")
    f = bvh.n_frames
    n = len(bvh.joints)
    trans = np.full((f, n, 3), np.nan)
    rots = np.full((f, n, 3, 3), np.nan)
    wanted = set(range(n)) if subset is None else set(subset)
    for j, joint in enumerate(bvh.joints):
        if j not in wanted:
            continue
        trans[:, j] = joint.offset
        rot_cols, order = [], ""
        for k, ch in enumerate(joint.channels):
            col = bvh.motion[:, joint.first_channel + k]
            low = ch.lower()
            if low in POSITION_CHANNELS:
                axis = POSITION_CHANNELS[low]
                add = position_mode == "add" or (position_mode == "root_adds" and joint.parent < 0)
                trans[:, j, axis] = col + joint.offset[axis] if add else col
            else:
                rot_cols.append(col)
                order += ROTATION_CHANNELS[low]
        if order:
            angles = np.stack(rot_cols, axis=-1)
            # Upper-case sequence = intrinsic rotations in the listed order: R = R_c1 R_c2 R_c3.
            rots[:, j] = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        else:
            rots[:, j] = np.eye(3)
    return trans, rots


def world_poses(bvh: BvhFile, scale: float = 1.0, position_mode: str = "root_adds",
                joints: list[str] | None = None) -> BvhPoses:
    """World position (metres = file units x ``scale``) and rotation of every joint in every frame.

    ``joints`` (names) restricts the work to those joints and their ancestors (the others are
    NaN): the mocap loader needs 7 of the CMU iClone rig's 141 joints.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise DataError(bvh.path, "scale", f"{scale!r} is not a positive number",
                        "give metres per file unit (0.01 for centimetres)")
    subset = None
    if joints is not None:
        subset = set()
        for name in joints:
            j = bvh.index(name)
            while j >= 0 and j not in subset:
                subset.add(j)
                j = bvh.joints[j].parent
    need = bvh.n_frames * len(bvh.joints) * 24 * 8  # local and world positions and rotations, float64
    if need > MAX_POSE_BYTES:
        raise DataError(bvh.path, "HIERARCHY", f"{len(bvh.joints)} joints x {bvh.n_frames} frames need "
                        f"{need / 1e9:.1f} GB of poses (limit {MAX_POSE_BYTES / 1e9:g} GB)",
                        "split the clip into shorter files, or remove joints the loader does not need")
    trans, rots = local_transforms(bvh, position_mode, None if subset is None else sorted(subset))
    f, n = trans.shape[:2]
    pos = np.full((f, n, 3), np.nan)
    world = np.full((f, n, 3, 3), np.nan)
    for j, joint in enumerate(bvh.joints):  # parents come before children in file order
        if subset is not None and j not in subset:
            continue
        if joint.parent < 0:
            pos[:, j] = trans[:, j] * scale
            world[:, j] = rots[:, j]
        else:
            p = joint.parent
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", world[:, p], trans[:, j]) * scale
            world[:, j] = world[:, p] @ rots[:, j]
    return BvhPoses(names=bvh.names, positions=pos, rotations=world)


def write_bvh(path: str | Path, joints: list[tuple[str, int, tuple[float, float, float], tuple[str, ...]]],
              motion: np.ndarray, frame_time: float) -> None:
    """Write a minimal BVH (for tests and converters).

    ``joints`` lists (name, parent index, offset, channels) in depth-first order; a name ending in
    '_end' with no channels is written as an End Site.
    """
    children: dict[int, list[int]] = {}
    for i, (_, parent, _, _) in enumerate(joints):
        children.setdefault(parent, []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, parent, offset, channels = joints[i]
        pad = "  " * depth
        if name.endswith("_end") and not channels:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}  OFFSET {offset[0]:.17g} {offset[1]:.17g} {offset[2]:.17g}")
        if channels:
            out.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        for c in children.get(i, []):
            emit(c, depth + 1)
        out.append(f"{pad}}}")

    emit(0, 0)
    motion = np.atleast_2d(np.asarray(motion, dtype=float))
    out += ["MOTION", f"Frames: {motion.shape[0]}", f"Frame Time: {frame_time:.9g}"]
    out += [" ".join(f"{v:.17g}" for v in row) for row in motion]
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")
