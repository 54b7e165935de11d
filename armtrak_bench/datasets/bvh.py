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

from ..errors import DataError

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


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages that point at the line."""

    def __init__(self, path: str, lines: list[str]):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, line in enumerate(lines, start=1):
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
        return value


def _parse_joint(tok: _Tokens, joints: list, parent: int, name: str, n_channels: list[int],
                 end_site: bool) -> None:
    tok.expect("{")
    tok.expect("OFFSET")
    offset = np.array([tok.number("OFFSET") for _ in range(3)])
    channels: tuple[str, ...] = ()
    if not end_site:
        token, line = tok.peek()
        if token.upper() == "CHANNELS":
            tok.next()
            count_tok, line = tok.next()
            if not count_tok.isdigit():
                raise DataError(f"{tok.path}:{line}", "CHANNELS", f"count '{count_tok}' is not an integer",
                                "write 'CHANNELS n name1 ... namen'")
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
    index = len(joints)
    joints.append(BvhJoint(name=name, parent=parent, offset=offset, channels=channels,
                           first_channel=n_channels[0], end_site=end_site))
    n_channels[0] += len(channels)
    while True:
        token, line = tok.next()
        upper = token.upper()
        if upper == "}":
            return
        if upper == "JOINT":
            child, _ = tok.next()
            _parse_joint(tok, joints, index, child, n_channels, end_site=False)
        elif upper == "END":
            tok.expect("Site")
            _parse_joint(tok, joints, index, f"{name}_end", n_channels, end_site=True)
        else:
            raise DataError(f"{tok.path}:{line}", "HIERARCHY",
                            f"unexpected '{token}' inside joint '{name}'",
                            "a joint holds OFFSET, CHANNELS, JOINT, End Site and a closing '}'")


def read_bvh(path: str | Path) -> BvhFile:
    """Parse a BVH file. Raises DataError (file:line, field, fix) on anything malformed."""
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise DataError(where, "file", "does not exist", "check the path (and ARMTRAK_DATA for shared data)")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise DataError(where, "file", f"is not text ({exc.reason} at byte {exc.start})",
                        "give a plain-text BVH file") from None
    lines = text.splitlines()
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if not lines or not lines[0].strip().upper().startswith("HIERARCHY"):
        raise DataError(f"{where}:1", "HIERARCHY", "the file does not start with HIERARCHY",
                        "give a BVH file (it starts with HIERARCHY, then ROOT)")
    if motion_at is None:
        raise DataError(where, "MOTION", "the file has no MOTION section",
                        "the file is truncated or not a BVH file: re-export it")
    tok = _Tokens(where, lines[1:motion_at])
    tok.items = [(t, n + 1) for t, n in tok.items]  # line numbers of the whole file
    tok.expect("ROOT")
    root, _ = tok.next()
    joints: list[BvhJoint] = []
    n_channels = [0]
    _parse_joint(tok, joints, -1, root, n_channels, end_site=False)
    if tok.pos != len(tok.items):
        token, line = tok.items[tok.pos]
        raise DataError(f"{where}:{line}", "HIERARCHY", f"unexpected '{token}' after the root joint",
                        "one ROOT per file is supported; remove the extra text")
    frame_time, n_frames, data_start = _motion_header(where, lines, motion_at)
    motion = _motion_table(where, lines, data_start, n_frames, n_channels[0])
    return BvhFile(path=where, joints=tuple(joints), frame_time=frame_time, motion=motion)


def _motion_header(where: str, lines: list[str], motion_at: int) -> tuple[float, int, int]:
    values = {}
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
            raise DataError(f"{where}:{i + 1}", key.title(), f"'{raw}' is not a number",
                            "write a number after the colon") from None
        i += 1
    n_frames = values["frames"]
    if n_frames != int(n_frames) or n_frames < 1:
        raise DataError(f"{where}:{motion_at + 2}", "Frames", f"{n_frames!r} is not a positive integer",
                        "write the number of frames")
    if not (np.isfinite(values["frame time"]) and values["frame time"] > 0):
        raise DataError(f"{where}:{motion_at + 3}", "Frame Time", f"{values['frame time']!r} is not positive",
                        "write seconds per frame, e.g. 0.0083333 for 120 fps")
    return values["frame time"], int(n_frames), i


def _motion_table(where: str, lines: list[str], start: int, n_frames: int, n_channels: int) -> np.ndarray:
    rows = [(k, line) for k, line in enumerate(lines[start:], start=start) if line.strip()]
    if len(rows) < n_frames:
        raise DataError(where, "MOTION", f"has {len(rows)} frame lines, the header says Frames: {n_frames}",
                        "the file is truncated: re-export it, or correct the Frames count")
    rows = rows[:n_frames]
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
