"""BVH reader: poses against an independent homogeneous-matrix chain, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtrak_bench.datasets.bvh import read_bvh, world_poses, write_bvh
from armtrak_bench.errors import DataError
from armtrak_bench.arm.frames import rot_x, rot_y, rot_z

AXIS_ROT = {"X": rot_x, "Y": rot_y, "Z": rot_z}


def _h(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = trans
    return m


def _reference_chain(joints, frame, position_mode="root_adds"):
    """World 4x4 of every joint for one frame, by plain matrix products (no shared code)."""
    out, col = [], 0
    for name, parent, offset, channels in joints:
        trans = np.array(offset, float)
        rot = np.eye(3)
        for ch in channels:
            v = frame[col]
            col += 1
            axis = "XYZ".index(ch[0])
            if ch.endswith("position"):
                add = position_mode == "add" or (position_mode == "root_adds" and parent < 0)
                trans[axis] = trans[axis] + v if add else v
            else:
                rot = rot @ AXIS_ROT[ch[0]](np.radians(v))
        local = _h(rot, trans)
        out.append(local if parent < 0 else out[parent] @ local)
    return out


SKELETON = [
    ("hips", -1, (0.0, 90.0, 0.0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")),
    ("chest", 0, (0.0, 20.0, 1.0), ("Yrotation", "Xrotation", "Zrotation")),
    ("arm", 1, (15.0, 5.0, 0.0), ("Xrotation", "Zposition", "Zrotation", "Xposition", "Yposition", "Yrotation")),
    ("hand", 2, (25.0, 0.0, 0.0), ("Zrotation", "Yrotation")),
    ("hand_end", 3, (8.0, 0.0, 0.0), ()),
]


def _motion(rng, n_frames):
    n_ch = sum(len(c) for *_, c in SKELETON)
    return rng.uniform(-170.0, 170.0, size=(n_frames, n_ch))


@pytest.mark.parametrize("mode", ["root_adds", "add", "replace"])
def test_world_poses_match_independent_matrix_chain(tmp_path, rng, mode):
    motion = _motion(rng, 7)
    path = tmp_path / "tiny.bvh"
    write_bvh(path, SKELETON, motion, 1 / 120)
    bvh = read_bvh(path)
    assert bvh.names == tuple(j[0] for j in SKELETON)
    assert bvh.joints[2].rotation_order == "XZY"
    poses = world_poses(bvh, scale=0.01, position_mode=mode)
    for f in range(motion.shape[0]):
        ref = _reference_chain(SKELETON, motion[f], mode)
        for j in range(len(SKELETON)):
            np.testing.assert_allclose(poses.rotations[f, j], ref[j][:3, :3], atol=1e-9)
            np.testing.assert_allclose(poses.positions[f, j], ref[j][:3, 3] * 0.01, atol=1e-9)


def test_joint_subset_equals_the_full_computation(tmp_path, rng):
    path = tmp_path / "tiny.bvh"
    write_bvh(path, SKELETON, _motion(rng, 4), 1 / 60)
    bvh = read_bvh(path)
    full = world_poses(bvh)
    part = world_poses(bvh, joints=["arm"])
    for j in (0, 1, 2):  # 'arm' and its ancestors
        np.testing.assert_array_equal(part.positions[:, j], full.positions[:, j])
        np.testing.assert_array_equal(part.rotations[:, j], full.rotations[:, j])
    assert np.isnan(part.positions[:, 3:]).all()
    with pytest.raises(DataError, match="no joint named"):
        world_poses(bvh, joints=["tail"])


def test_zero_rotation_gives_offsets_summed(tmp_path):
    """Closed form: with every angle zero, positions are the cumulative offsets."""
    n_ch = sum(len(c) for *_, c in SKELETON)
    motion = np.zeros((1, n_ch))
    path = tmp_path / "rest.bvh"
    write_bvh(path, SKELETON, motion, 1 / 30)
    poses = world_poses(read_bvh(path), position_mode="add")
    expected = np.cumsum([j[2] for j in SKELETON], axis=0)
    np.testing.assert_allclose(poses.positions[0], expected, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.floats(-179, 179), st.floats(-89, 89), st.floats(-179, 179))
def test_bone_lengths_are_invariant_to_rotations(tmp_path_factory, a, b, c):
    """Rotations never change a bone's length (translations of non-positional joints fixed)."""
    joints = [("root", -1, (0.0, 0.0, 0.0), ("Zrotation", "Yrotation", "Xrotation")),
              ("a", 0, (3.0, 4.0, 0.0), ("Xrotation", "Yrotation", "Zrotation")),
              ("a_end", 1, (0.0, 0.0, 12.0), ())]
    path = tmp_path_factory.mktemp("bvh") / "len.bvh"
    write_bvh(path, joints, np.array([[a, b, c, c, a, b]]), 0.01)
    pos = world_poses(read_bvh(path)).positions[0]
    assert np.linalg.norm(pos[1] - pos[0]) == pytest.approx(5.0, abs=1e-9)
    assert np.linalg.norm(pos[2] - pos[1]) == pytest.approx(12.0, abs=1e-9)


def _good_text(tmp_path):
    path = tmp_path / "good.bvh"
    write_bvh(path, SKELETON, np.zeros((3, 17)), 0.01)
    return path.read_text().splitlines()


def _write(tmp_path, lines):
    path = tmp_path / "bad.bvh"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_unknown_channel_names_file_line_and_fix(tmp_path):
    lines = _good_text(tmp_path)
    k = next(i for i, line in enumerate(lines) if "Yrotation Xrotation Zrotation" in line)
    lines[k] = lines[k].replace("Xrotation", "Wrotation")
    with pytest.raises(DataError) as err:
        read_bvh(_write(tmp_path, lines))
    msg = str(err.value)
    assert f"bad.bvh:{k + 1}" in msg and "Wrotation" in msg and "CHANNELS" in msg and "Fix:" in msg


def test_truncated_motion_is_reported(tmp_path):
    lines = _good_text(tmp_path)[:-1]
    with pytest.raises(DataError, match="truncated"):
        read_bvh(_write(tmp_path, lines))


def test_short_frame_line_names_its_line(tmp_path):
    lines = _good_text(tmp_path)
    lines[-2] = " ".join(lines[-2].split()[:-1])
    with pytest.raises(DataError, match=rf"bad.bvh:{len(lines) - 1}.*16 values.*17 channels"):
        read_bvh(_write(tmp_path, lines))


def test_non_numeric_value_and_nan(tmp_path):
    lines = _good_text(tmp_path)
    lines[-1] = lines[-1].replace("0", "x", 1)
    with pytest.raises(DataError, match="not a number"):
        read_bvh(_write(tmp_path, lines))
    lines = _good_text(tmp_path)
    lines[-1] = "nan " + " ".join(lines[-1].split()[1:])
    with pytest.raises(DataError, match="NaN or inf"):
        read_bvh(_write(tmp_path, lines))


def test_missing_file_empty_file_and_unbalanced_braces(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        read_bvh(tmp_path / "nope.bvh")
    with pytest.raises(DataError, match="HIERARCHY"):
        read_bvh(_write(tmp_path, [""]))
    lines = _good_text(tmp_path)
    motion = lines.index("MOTION")
    del lines[motion - 1]  # drop the root's closing brace
    with pytest.raises(DataError, match="ends inside the hierarchy"):
        read_bvh(_write(tmp_path, lines))


def test_bad_header_values(tmp_path):
    lines = _good_text(tmp_path)
    k = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    lines[k] = "Frame Time: 0"
    with pytest.raises(DataError, match="Frame Time"):
        read_bvh(_write(tmp_path, lines))


def test_shared_bvh_files_parse_with_manifest_bone_lengths(shared_data):
    """Every shared clip parses; its arm bones have the manifest's lengths (units from the manifest)."""
    import pandas as pd

    manifest = pd.read_csv(shared_data / "mocap" / "manifest.csv")
    scale = {"cm": 0.01, "cmu": 0.0254 / 0.45}
    for row in manifest.itertuples():
        bvh = read_bvh(shared_data / "mocap" / row.file)
        assert bvh.n_frames == row.frames
        names = row.left_arm_joints.split("/")
        poses = world_poses(bvh, scale[row.units], joints=names)
        sh, el, wr = (poses.index(n) for n in names)
        lu = np.linalg.norm(poses.positions[:, el] - poses.positions[:, sh], axis=-1)
        lf = np.linalg.norm(poses.positions[:, wr] - poses.positions[:, el], axis=-1)
        assert np.median(lu) * 100 == pytest.approx(row.upper_arm_cm, abs=0.01), row.file
        assert np.median(lf) * 100 == pytest.approx(row.forearm_cm, abs=0.01), row.file


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_fuzzed_bvh_never_crashes_the_reader(tmp_path_factory, data):
    """Random token deletions, duplications and garbage: a DataError or a clean parse, nothing else."""
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "f.bvh"
    write_bvh(path, SKELETON, np.zeros((2, 17)), 0.01)
    tokens = path.read_text().replace("\n", " \n ").split(" ")
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(tokens) - 1))
        op = data.draw(st.sampled_from(["delete", "duplicate", "garbage"]))
        if op == "delete":
            del tokens[i]
        elif op == "duplicate":
            tokens.insert(i, tokens[i])
        else:
            tokens[i] = data.draw(st.sampled_from(["{", "}", "JOINT", "x", "1e999", "-", "CHANNELS", "End"]))
    path.write_text(" ".join(tokens))
    try:
        poses = world_poses(read_bvh(path))
        assert np.all(np.isfinite(poses.positions))
    except DataError as exc:
        assert "Fix:" in str(exc)
