"""BVH motion files: parse, write, forward kinematics.

Conventions (those of the BVH format):

- A joint's local transform maps child coordinates to parent coordinates:
  ``x_parent = R_local @ x_child + t_local`` with ``t_local`` the joint's OFFSET, or, for a joint
  that has position channels (6-channel joints, the root), the per-frame position channels, which
  REPLACE the offset (absent position axes keep the offset's value).
- Rotation channels compose in the listed order: ``Zrotation Xrotation Yrotation`` is
  ``R = Rz @ Rx @ Ry`` (:func:`smartmocap.geometry.rotations.euler_to_matrix`), in degrees.
- Any number (0-3) of rotation channels and (0-3) position channels per joint, in any order.

Everything here stays in the file's own axes and units; :mod:`smartmocap.data.retarget` converts
to the Z-up metric world.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

_VALID_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


@dataclass
class Bvh:
    """One BVH file in memory (file axes and units).

    J joints in file order (parents before children), N frames, C = sum of channel counts.
    """

    names: list[str]
    """Joint names, file order (End Sites are not joints)."""
    parents: list[int]
    """Parent index per joint, -1 for the root(s)."""
    offsets: np.ndarray
    """(J, 3) float64 OFFSET of each joint in its parent's frame."""
    channels: list[list[str]]
    """Channel names per joint, in file order (e.g. ``["Xposition", ..., "Yrotation"]``)."""
    frame_time: float
    """Seconds per frame."""
    motion: np.ndarray
    """(N, C) float64 channel values, joints in file order, degrees for rotations."""
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    """Joint index -> (3,) End Site offset, kept so that a written file keeps its end sites."""

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        """Frame rate; snapped to the nearest integer when within 0.01 % of it (files store
        ``Frame Time: 0.0333333``)."""
        f = 1.0 / self.frame_time
        r = round(f)
        return float(r) if r > 0 and abs(f - r) < 1e-4 * r else f

    def joint_index(self, name: str) -> int:
        return self.names.index(name)

    def channel_slices(self) -> list[slice]:
        """Column range of each joint's channels in :attr:`motion`."""
        out, c = [], 0
        for ch in self.channels:
            out.append(slice(c, c + len(ch)))
            c += len(ch)
        return out


def _tokens(text: str) -> list[str]:
    return text.replace("{", " { ").replace("}", " } ").split()


def read_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file. Raises :class:`InputError` on anything malformed (never NaN output)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(path, f"cannot read BVH file ({e.strerror})") from None
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise InputError(path, "not a BVH file: no MOTION section")
    tok = _tokens(head)
    if not tok or tok[0] != "HIERARCHY":
        raise InputError(path, "not a BVH file: does not start with HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []  # joint index per open brace; -2 marks an End Site block
    pending: int | None = None
    i = 1

    def need(n: int) -> None:
        if i + n > len(tok):
            raise InputError(path, "hierarchy ends unexpectedly")

    def floats(k: int) -> list[float]:
        try:
            vals = [float(v) for v in tok[i:i + k]]
        except ValueError:
            raise InputError(path, f"expected {k} numbers after OFFSET, got {tok[i:i + k]}") from None
        if not np.all(np.isfinite(vals)):
            raise InputError(path, "non-finite OFFSET value")
        return vals

    while i < len(tok):
        t = tok[i]
        if t in ("ROOT", "JOINT"):
            need(2)
            name = tok[i + 1]
            if name in names:
                raise InputError(path, f"joint name {name!r} appears twice")
            if t == "JOINT" and not stack:
                raise InputError(path, f"JOINT {name!r} outside of any ROOT")
            parent = -1 if t == "ROOT" else stack[-1]
            if parent == -2:
                raise InputError(path, f"JOINT {name!r} inside an End Site")
            names.append(name)
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            pending = len(names) - 1
            i += 2
        elif t == "End":
            need(2)
            if not stack or stack[-1] < 0:
                raise InputError(path, "End Site outside of a joint")
            pending = -2
            i += 2
        elif t == "{":
            if pending is None:
                raise InputError(path, "unexpected '{' in hierarchy")
            stack.append(pending)
            pending = None
            i += 1
        elif t == "}":
            if not stack:
                raise InputError(path, "unbalanced '}' in hierarchy")
            stack.pop()
            i += 1
        elif t == "OFFSET":
            need(4)
            i += 1
            vals = floats(3)
            if not stack:
                raise InputError(path, "OFFSET outside of a joint")
            if stack[-1] == -2:
                end_sites[stack[-2]] = np.asarray(vals, dtype=np.float64)
            else:
                offsets[stack[-1]] = vals
            i += 3
        elif t == "CHANNELS":
            need(2)
            if not stack or stack[-1] < 0:
                raise InputError(path, "CHANNELS outside of a joint")
            try:
                k = int(tok[i + 1])
            except ValueError:
                raise InputError(path, f"bad channel count {tok[i + 1]!r}") from None
            need(2 + k)
            ch = tok[i + 2:i + 2 + k]
            bad = [c for c in ch if c not in _VALID_CHANNELS]
            if bad or len(set(ch)) != len(ch):
                raise InputError(path, f"joint {names[stack[-1]]!r}: bad channels {ch}")
            channels[stack[-1]] = list(ch)
            i += 2 + k
        else:
            raise InputError(path, f"unexpected token {t!r} in hierarchy")
    if stack:
        raise InputError(path, "unbalanced braces in hierarchy")
    if not names:
        raise InputError(path, "no joints in hierarchy")

    # MOTION section
    lines = body.strip().splitlines()
    n_frames, frame_time, k = None, None, 0
    while k < len(lines) and (n_frames is None or frame_time is None):
        line = lines[k].strip()
        k += 1
        if not line:
            continue
        key, _, val = line.partition(":")
        try:
            if key.strip().lower() == "frames":
                n_frames = int(val)
            elif key.strip().lower() == "frame time":
                frame_time = float(val)
            else:
                raise ValueError
        except ValueError:
            raise InputError(path, f"bad MOTION header line {line!r}") from None
    if n_frames is None or frame_time is None:
        raise InputError(path, "MOTION section lacks 'Frames:' or 'Frame Time:'")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(path, f"frame time must be positive (got {frame_time})")
    n_ch = sum(len(c) for c in channels)
    try:
        data = np.array(" ".join(lines[k:]).split(), dtype=np.float64)
    except ValueError:
        raise InputError(path, "non-numeric value in MOTION data") from None
    if n_ch == 0:
        raise InputError(path, "no channels in hierarchy")
    if data.size % n_ch != 0:
        raise InputError(path, f"MOTION data has {data.size} values, not a multiple of the {n_ch} channels")
    got = data.size // n_ch
    if got < n_frames:
        raise InputError(path, f"header says {n_frames} frames but the file holds {got}")
    motion = data.reshape(got, n_ch)[:n_frames]
    if n_frames == 0:
        raise InputError(path, "no frames")
    if not np.all(np.isfinite(motion)):
        raise InputError(path, "NaN or infinite value in MOTION data")
    return Bvh(names, parents, np.asarray(offsets, dtype=np.float64), channels, float(frame_time),
               motion, end_sites)


def depth_first_order(parents: Sequence[int]) -> list[int]:
    """Joint ids in the depth-first order a BVH hierarchy lists them (children by id), from the
    ``parents`` (-1 for a root)."""
    children: dict[int, list[int]] = {j: [] for j in range(-1, len(parents))}
    for j, p in enumerate(parents):
        children[p].append(j)
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in children[j]:
            visit(c)

    for r in children[-1]:
        visit(r)
    return order


def write_bvh(path: str | Path, bvh: Bvh, precision: int = 6) -> None:
    """Write ``bvh`` as a BVH file (tab-indented, ``precision`` decimals)."""
    children: dict[int, list[int]] = {j: [] for j in range(-1, len(bvh.names))}
    for j, p in enumerate(bvh.parents):
        children[p].append(j)
    fmt = f"{{:.{precision}f}}"
    out: list[str] = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if bvh.parents[j] < 0 else 'JOINT'} {bvh.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET " + " ".join(fmt.format(v) for v in bvh.offsets[j]))
        out.append(f"{ind}\tCHANNELS {len(bvh.channels[j])} " + " ".join(bvh.channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            es = bvh.end_sites.get(j, np.zeros(3))
            out.extend([f"{ind}\tEnd Site", f"{ind}\t{{",
                        f"{ind}\t\tOFFSET " + " ".join(fmt.format(v) for v in es), f"{ind}\t}}"])
        out.append(f"{ind}}}")

    # the file's channel order is the depth-first order; require it to match joint order
    if depth_first_order(bvh.parents) != list(range(len(bvh.names))):
        raise ValueError("write_bvh needs joints in depth-first order (as read_bvh returns them)")
    for r in children[-1]:
        emit(r, 0)
    out += ["MOTION", f"Frames: {bvh.num_frames}", f"Frame Time: {bvh.frame_time:.7f}"]
    out += [" ".join(fmt.format(v) for v in row) for row in bvh.motion]
    Path(path).write_text("\n".join(out) + "\n")


def local_transforms(bvh: Bvh, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame local rotations and translations.

    Returns ``R_local (N, J, 3, 3)`` and ``t_local (N, J, 3)`` (file units).
    """
    n, J = bvh.num_frames, len(bvh.names)
    motion = torch.as_tensor(bvh.motion, dtype=dtype)
    R = torch.eye(3, dtype=dtype).expand(n, J, 3, 3).clone()
    t = torch.as_tensor(bvh.offsets, dtype=dtype).expand(n, J, 3).clone()
    for j, sl in enumerate(bvh.channel_slices()):
        cols = motion[:, sl]
        rot_axes, rot_cols = "", []
        for c, name in enumerate(bvh.channels[j]):
            if name.endswith("position"):
                t[:, j, "XYZ".index(name[0])] = cols[:, c]
            else:
                rot_axes += name[0]
                rot_cols.append(cols[:, c])
        if rot_axes:
            ang = torch.stack(rot_cols, -1)
            while len(rot_axes) < 3:  # pad with zero-angle rotations
                rot_axes += "X"
                ang = torch.cat([ang, torch.zeros_like(ang[:, :1])], -1)
            R[:, j] = rot.euler_to_matrix(ang, rot_axes, degrees=True)
    return R, t


def forward_kinematics(R_local: torch.Tensor, t_local: torch.Tensor, parents: list[int]
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Global joint frames from local ones.

    ``R_local (..., J, 3, 3), t_local (..., J, 3) -> (positions (..., J, 3), R_global (..., J, 3, 3))``
    in the file's axes and units. ``parents[j] < j`` is required.
    """
    Rg: list[torch.Tensor] = []
    pos: list[torch.Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            Rg.append(R_local[..., j, :, :])
            pos.append(t_local[..., j, :])
        else:
            if p >= j:
                raise ValueError("parents must precede children")
            Rg.append(Rg[p] @ R_local[..., j, :, :])
            pos.append(pos[p] + (Rg[p] @ t_local[..., j, :, None])[..., 0])
    return torch.stack(pos, -2), torch.stack(Rg, -3)


def bvh_positions(bvh: Bvh, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint positions ``(N, J, 3)`` and global rotations ``(N, J, 3, 3)`` of a whole file."""
    R, t = local_transforms(bvh, dtype)
    return forward_kinematics(R, t, bvh.parents)


def motion_from_rotations(R_local: np.ndarray | torch.Tensor, root_pos: np.ndarray | torch.Tensor,
                          channels: list[list[str]], offsets: np.ndarray,
                          joint_pos: np.ndarray | None = None) -> np.ndarray:
    """Channel values that reproduce given local rotations (the inverse of :func:`local_transforms`).

    ``R_local (N, J, 3, 3)``, ``root_pos (N, 3)`` for the position channels of joint 0, and optional
    ``joint_pos (N, J, 3)`` for the position channels of other joints (default: their offsets).
    Every joint needs exactly 3 rotation channels (any Tait-Bryan order). Returns ``(N, C)``.
    """
    R_local = torch.as_tensor(R_local, dtype=torch.float64)
    n, J = R_local.shape[:2]
    pos = np.broadcast_to(offsets, (n, J, 3)).copy() if joint_pos is None else np.array(joint_pos, dtype=np.float64)
    pos[:, 0] = np.asarray(root_pos, dtype=np.float64)
    cols: list[np.ndarray] = []
    for j in range(J):
        axes = "".join(c[0] for c in channels[j] if c.endswith("rotation"))
        if len(axes) != 3:
            raise ValueError(f"joint {j}: motion_from_rotations needs 3 rotation channels")
        ang = rot.matrix_to_euler(R_local[:, j], axes, degrees=True).numpy()
        k = 0
        for c in channels[j]:
            if c.endswith("position"):
                cols.append(pos[:, j, "XYZ".index(c[0])])
            else:
                cols.append(ang[:, k])
                k += 1
    return np.stack(cols, -1)
