"""BVH parse / write / forward kinematics."""

import math

import numpy as np
import pytest
import torch

from smartmocap.data.bvh import Bvh, bvh_positions, local_transforms, motion_from_rotations, read_bvh, write_bvh
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

HEADER = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT a
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT b
    {
      OFFSET 5 0 0
      CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 2 0
      }
    }
  }
  JOINT c
  {
    OFFSET 0 -3 0
    CHANNELS 1 Yrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
"""


def _file(tmp_path, rows, frame_time="0.0333333", name="t.bvh", header=HEADER):
    body = "\n".join(" ".join(str(v) for v in r) for r in rows)
    p = tmp_path / name
    p.write_text(header + f"MOTION\nFrames: {len(rows)}\nFrame Time: {frame_time}\n" + body + "\n")
    return p


def test_parse_structure_and_fps(tmp_path):
    p = _file(tmp_path, [[0] * 16, [1] * 16])
    b = read_bvh(p)
    assert b.names == ["root", "a", "b", "c"]
    assert b.parents == [-1, 0, 1, 0]
    assert [len(c) for c in b.channels] == [6, 3, 6, 1]
    assert b.num_frames == 2 and b.motion.shape == (2, 16)
    assert b.fps == 30.0  # 0.0333333 snaps to 30
    np.testing.assert_allclose(b.end_sites[2], [0, 2, 0])


def test_fk_known_values_and_position_channels_replace_offset(tmp_path):
    # root at (1,2,3) rotated 90 deg about Z; a: no rotation; b: position channels (7,0,0),
    # c: 90 deg about Y.
    row = [1, 2, 3, 90, 0, 0] + [0, 0, 0] + [7, 0, 0, 0, 0, 0] + [90]
    pos, Rg = bvh_positions(read_bvh(_file(tmp_path, [row])))
    pos = pos[0].numpy()
    # Rz(90) maps x -> y
    np.testing.assert_allclose(pos[0], [1, 2, 3], atol=1e-9)
    np.testing.assert_allclose(pos[1], [1, 12, 3], atol=1e-9)
    np.testing.assert_allclose(pos[2], [1, 19, 3], atol=1e-9)  # 7 (channel), not the offset 5
    np.testing.assert_allclose(pos[3], [4, 2, 3], atol=1e-9)  # offset (0,-3,0) -> Rz(90) -> (3,0,0)
    Ry90 = rot.euler_to_matrix(torch.tensor([0.0, 90.0, 0.0], dtype=torch.float64), "XYZ", degrees=True)
    assert torch.allclose(Rg[0, 3], Rg[0, 0] @ Ry90, atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX", "ZYX"])
def test_euler_order_follows_channel_order(tmp_path, order):
    ch = " ".join(a + "rotation" for a in order)
    header = f"""HIERARCHY
ROOT r
{{
  OFFSET 0 0 0
  CHANNELS 3 {ch}
  JOINT k
  {{
    OFFSET 1 2 3
    CHANNELS 3 {ch}
    End Site
    {{
      OFFSET 0 0 0
    }}
  }}
}}
"""
    ang = [30.0, -50.0, 70.0]
    b = read_bvh(_file(tmp_path, [ang + [0, 0, 0]], header=header))
    R, _ = local_transforms(b)
    expect = rot.euler_to_matrix(torch.tensor(ang, dtype=torch.float64), order, degrees=True)
    assert torch.allclose(R[0, 0], expect, atol=1e-12)
    # and equals the product of the elementary rotations in listed order
    E = torch.eye(3, dtype=torch.float64)
    for a, v in zip(order, ang):
        E = E @ rot.euler_to_matrix(torch.tensor([v, 0, 0], dtype=torch.float64), a + "XX", degrees=True)
    assert torch.allclose(R[0, 0], E, atol=1e-12)


def test_write_read_round_trip(tmp_path):
    g = torch.Generator().manual_seed(0)
    n = 7
    R = rot.random_rotation((n, 4), g, torch.float64)
    b0 = read_bvh(_file(tmp_path, [[0] * 16]))
    # joint c has one channel; give it three for motion_from_rotations
    b0.channels[3] = ["Zrotation", "Yrotation", "Xrotation"]
    root = np.random.default_rng(1).normal(size=(n, 3))
    motion = motion_from_rotations(R, root, b0.channels, b0.offsets)
    b = Bvh(b0.names, b0.parents, b0.offsets, b0.channels, 1 / 60, motion, b0.end_sites)
    write_bvh(tmp_path / "w.bvh", b)
    b2 = read_bvh(tmp_path / "w.bvh")
    assert b2.names == b.names and b2.parents == b.parents and b2.channels == b.channels
    assert b2.fps == pytest.approx(60.0)
    np.testing.assert_allclose(b2.motion, b.motion, atol=1e-6)
    R2, t2 = local_transforms(b2)
    assert torch.allclose(R2, R, atol=1e-6)
    np.testing.assert_allclose(t2[:, 0].numpy(), root, atol=1e-6)
    np.testing.assert_allclose(b2.end_sites[2], b0.end_sites[2])


@pytest.mark.parametrize("text,msg", [
    ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n", "no MOTION"),
    (HEADER + "MOTION\nFrames: 3\nFrame Time: 0.03\n" + " ".join(["0"] * 32) + "\n", "header says 3 frames"),
    (HEADER + "MOTION\nFrames: 1\nFrame Time: 0.03\n" + " ".join(["0"] * 15) + " nan\n", "NaN"),
    (HEADER + "MOTION\nFrames: 1\nFrame Time: 0.03\n" + " ".join(["0"] * 15) + " x\n", "non-numeric"),
    (HEADER + "MOTION\nFrames: 1\nFrame Time: 0\n" + " ".join(["0"] * 16) + "\n", "frame time"),
    (HEADER.replace("CHANNELS 1 Yrotation", "CHANNELS 1 Wrotation") + "MOTION\nFrames: 1\nFrame Time: 0.03\n0\n",
     "bad channels"),
    (HEADER[:-3] + "MOTION\nFrames: 1\nFrame Time: 0.03\n" + " ".join(["0"] * 16) + "\n", "unbalanced"),
    ("garbage", "no MOTION"),
])
def test_bad_files_raise_input_error(tmp_path, text, msg):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(InputError, match=msg) as e:
        read_bvh(p)
    assert e.value.path == p


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


def test_fk_matches_manual_chain():
    # two-joint chain, rotation of the parent moves the child on a circle
    from smartmocap.data.bvh import forward_kinematics

    ang = torch.linspace(0, math.pi, 5, dtype=torch.float64)
    R = torch.eye(3, dtype=torch.float64).repeat(5, 2, 1, 1)
    R[:, 0] = rot.rotation_about_z(ang)
    t = torch.tensor([[0.0, 0, 0], [2.0, 0, 0]], dtype=torch.float64).expand(5, 2, 3)
    pos, _ = forward_kinematics(R, t, [-1, 0])
    assert torch.allclose(pos[:, 1, 0], 2 * torch.cos(ang), atol=1e-12)
    assert torch.allclose(pos[:, 1, 1], 2 * torch.sin(ang), atol=1e-12)
