"""Retarget a BVH skeleton onto the body model (shape, joint rotations, root translation).

A joint mapping (YAML, see ``presets/bandai.yaml``) names, for SMPL joints, the BVH joint (or a
blend of BVH joints) at the same place. Per clip:

1. BVH forward kinematics in the file's axes, then the world: ``x_w = M @ x_bvh * units_to_m``
   with ``M`` the change of axes to Z up (for ``up_axis: Y`` the rotation of +90 deg about X,
   ``(x, y, z) -> (x, -z, y)``); global BVH rotations become ``M @ R_bvh``. Resampled to
   ``fps`` (slerp / linear) when the file has another frame rate.
2. Shape: betas fitted to the mapped bone lengths (median over the clip), with a small prior.
3. Initialization, per frame and analytically: every joint's global orientation is its parent's
   times the smallest rotation that points its bone(s) at the mapped descendant(s) (Kabsch for
   several). From it a fixed per-joint rest-offset correction ``C_j`` (a rotation) is found so that
   ``G_j ~ (M R_bvh_j) C_j`` over the clip; joints whose orientation positions do not observe
   (head, wrists, toes) take their parent's correction, or the root's (mapping
   ``end_correction: root``, for skeletons whose joint frames are all parallel in the zero pose).
   With ``flat_feet: true`` (skeletons whose ankle and toe joints sit at other heights than the
   body model's, so that the line between them has another slope) the ankles' and toes'
   corrections are instead calibrated on the frames where the foot is planted, a planted foot
   being flat: there the body's foot is its rest foot (sole level) turned to the BVH foot's
   heading (:func:`flat_foot_rotations`), and the toes' positions no longer pull the foot's pitch
   (their position weight is 0).
4. Joint rotations (6D) and root translation of all frames at once (Adam): squared joint
   position error + ``w_orient`` * distance to the corrected BVH orientations (fixes twist and
   end joints) + ``w_prior`` * local rotation of joints without a BVH counterpart toward zero
   + ``w_smooth`` * joint acceleration.
5. Floor at z = 0 (:func:`smartmocap.data.amass.estimate_floor` on the fitted toes and pelvis)
   and foot contact labels (:func:`smartmocap.data.amass.foot_contacts`), stored as ``contacts``.

Fit quality, per frame: the residual, the mean distance (cm) between the mapped body joints and
their BVH targets (position weights); the bone-direction error, the mean angle (degrees) between
the body's and the BVH's direction from each mapped joint's nearest mapped ancestor to it, over
all bones and per bone chain (:data:`CHAINS`: spine with neck and head, each leg, each arm), so
that a folded spine shows in its own number.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import Tensor

from smartmocap.body.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_BODY_JOINTS, PARENTS
from smartmocap.data.amass import (
    TOE_JOINTS,
    AmassClip,
    FloorConfig,
    estimate_floor,
    foot_contacts,
    joint_speeds,
    resample_linear,
    resample_rotations,
    sole_offset,
)
from smartmocap.data.bvh import Bvh, bvh_positions
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

PRESET_DIR = Path(__file__).resolve().parent / "presets"
FOOT_PAIRS = ((JOINT_INDEX["left_ankle"], JOINT_INDEX["left_foot"]), (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_foot"]))
"""(ankle, toe) SMPL joint ids of each foot."""
PLANTED_SPEED = 0.15
"""A foot is planted for :func:`planted_frames` when its ankle and toe move slower than this (m/s)..."""
PLANTED_HEIGHT = 0.03
"""... and its toe is within this (m) of the clip's toe floor (its 5th-percentile height)."""
PLANTED_MIN_FRAMES = 5
"""Fewer planted frames than this: the foot keeps the position-based correction."""
PRESETS = ("bandai", "cmu")

CHAINS: dict[str, tuple[str, ...]] = {
    "spine": ("spine1", "spine2", "spine3", "neck", "head"),
    "left_leg": ("left_hip", "left_knee", "left_ankle", "left_foot"),
    "right_leg": ("right_hip", "right_knee", "right_ankle", "right_foot"),
    "left_arm": ("left_collar", "left_shoulder", "left_elbow", "left_wrist"),
    "right_arm": ("right_collar", "right_shoulder", "right_elbow", "right_wrist"),
}
"""Bone chains of the per-chain direction error: a mapped bone (joint, nearest mapped ancestor)
belongs to the chain of its joint (the pelvis is the root, no bone)."""


# ---------------------------------------------------------------------------------------------
# Joint mapping
# ---------------------------------------------------------------------------------------------
@dataclass
class JointTarget:
    """One SMPL joint's target in the BVH."""

    smpl: int
    """SMPL joint index (0..21)."""
    blend: dict[str, float]
    """BVH joint name -> weight of its position (weights sum to 1)."""
    weight: float = 1.0
    """Weight of this joint's position error."""
    orient: str | None = None
    """BVH joint whose global rotation this joint follows (None: positions only)."""


@dataclass
class JointMapping:
    """A BVH skeleton -> SMPL joint mapping (one preset YAML)."""

    name: str
    """Preset or file name."""
    up_axis: str
    """The BVH's up axis: Y or Z."""
    units_to_m: float
    """Metres per BVH unit (0.01 for centimetres)."""
    targets: list[JointTarget]
    """Mapped SMPL joints."""
    unmapped: list[str] = field(default_factory=list)
    """SMPL joints with no BVH counterpart (documentation; they get the zero-rotation prior)."""
    source: str = ""
    """Where the mapping was read from."""
    end_correction: str = "parent"
    """Rest-offset correction of the joints whose orientation positions do not observe (head,
    wrists, toes): ``parent`` (their parent's, right when the BVH's joint frames follow its bones,
    as Bandai's) or ``root`` (the root's, right when every BVH joint frame is parallel to the
    world in the BVH's zero pose and SMPL's zero pose has the same end-joint frames, as CMU's)."""
    flat_feet: bool = False
    """Calibrate the feet on their planted frames (module docstring, step 3): for a skeleton whose
    ankle-to-toe line slopes otherwise than the body model's (Bandai's: 40 deg when the actor
    stands, the stand-in's 17.5 deg with its sole level), so that matching the toes' positions
    tilts the body's planted feet toes-down and lifts its heels."""

    def bvh_joints(self) -> set[str]:
        return {n for t in self.targets for n in t.blend} | {t.orient for t in self.targets if t.orient}

    def check(self, bvh: Bvh, path: str | Path) -> None:
        """Raise :class:`InputError` naming the BVH when it lacks a mapped joint."""
        missing = sorted(self.bvh_joints() - set(bvh.names))
        if missing:
            raise InputError(path, f"joint mapping {self.name!r} names joint(s) {', '.join(missing)} "
                                   f"which this BVH lacks (it has: {', '.join(bvh.names)})")


def _mapping_from_dict(d: Any, source: Path) -> JointMapping:
    if not isinstance(d, dict) or not isinstance(d.get("joints"), dict):
        raise InputError(source, "joint mapping must be a mapping with a 'joints:' table "
                                 "(SMPL joint -> BVH joint)")
    up = str(d.get("up_axis", "Y")).upper()
    if up not in ("Y", "Z"):
        raise InputError(source, f"up_axis must be Y or Z (got {up!r})")
    try:
        units = float(d.get("units_to_m", 0.01))
    except (TypeError, ValueError):
        raise InputError(source, "units_to_m must be a number") from None
    if not (units > 0 and math.isfinite(units)):
        raise InputError(source, f"units_to_m must be positive (got {units})")
    targets = []
    for smpl_name, spec in d["joints"].items():
        if smpl_name not in JOINT_INDEX or JOINT_INDEX[smpl_name] >= NUM_BODY_JOINTS:
            raise InputError(source, f"unknown SMPL body joint {smpl_name!r} (known: {', '.join(JOINT_NAMES[:22])})")
        weight, orient = 1.0, None
        if isinstance(spec, str):
            blend, orient = {spec: 1.0}, spec
        elif isinstance(spec, dict) and "bvh" in spec:
            b = spec["bvh"]
            if isinstance(b, str):
                blend, orient = {b: 1.0}, b
            elif isinstance(b, dict) and b:
                blend = {str(k): float(v) for k, v in b.items()}
            else:
                raise InputError(source, f"{smpl_name}: 'bvh' must be a joint name or {{name: weight}}")
            weight = float(spec.get("weight", 1.0))
            if "orient" in spec:
                orient = spec["orient"] if spec["orient"] else None
        else:
            raise InputError(source, f"{smpl_name}: expected a BVH joint name or {{bvh: ..., weight: ...}}")
        total = sum(blend.values())
        if total <= 0 or weight < 0:
            raise InputError(source, f"{smpl_name}: weights must be positive")
        targets.append(JointTarget(JOINT_INDEX[smpl_name], {k: v / total for k, v in blend.items()},
                                   weight, None if orient is None else str(orient)))
    if not any(t.smpl == 0 for t in targets):
        raise InputError(source, "the mapping must map 'pelvis' (the root)")
    unmapped = [str(u) for u in d.get("unmapped", [])]
    end = str(d.get("end_correction", "parent"))
    if end not in ("parent", "root"):
        raise InputError(source, f"end_correction must be 'parent' or 'root' (got {end!r})")
    flat = d.get("flat_feet", False)
    if not isinstance(flat, bool):
        raise InputError(source, f"flat_feet must be true or false (got {flat!r})")
    oriented, names = {t.smpl for t in targets if t.orient}, {t.smpl for t in targets}
    if flat and not any(a in oriented and f in names for a, f in FOOT_PAIRS):
        raise InputError(source, "flat_feet needs an ankle with an orientation and its toe joint mapped "
                                 "(left_ankle and left_foot, or right_ankle and right_foot)")
    return JointMapping(str(d.get("name", source.stem)), up, units, targets, unmapped, str(source), end, flat)


def load_mapping(spec: str | Path) -> JointMapping:
    """A preset name (``bandai``, ``cmu``) or a YAML path -> :class:`JointMapping`."""
    path = PRESET_DIR / f"{spec}.yaml" if str(spec) in PRESETS else Path(spec)
    if not path.is_file():
        raise InputError(path, f"joint mapping not found (presets: {', '.join(PRESETS)}, or a YAML file)")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(path, f"invalid YAML: {e}") from None
    return _mapping_from_dict(d, path)


def mapping_to_dict(m: JointMapping) -> dict[str, Any]:
    """The YAML-able form of a mapping (as :func:`load_mapping` reads it)."""
    joints: dict[str, Any] = {}
    for t in m.targets:
        name = JOINT_NAMES[t.smpl]
        if len(t.blend) == 1 and t.weight == 1.0 and t.orient == next(iter(t.blend)):
            joints[name] = t.orient
        else:
            joints[name] = {"bvh": dict(t.blend), "weight": t.weight, "orient": t.orient}
    d = {"name": m.name, "up_axis": m.up_axis, "units_to_m": m.units_to_m, "joints": joints,
         "unmapped": list(m.unmapped)}
    if m.end_correction != "parent":  # the defaults stay out (config files of earlier imports)
        d["end_correction"] = m.end_correction
    if m.flat_feet:
        d["flat_feet"] = True
    return d


def axes_to_zup(up_axis: str) -> Tensor:
    """Change of axes from the BVH frame to our Z-up world. ``-> (3, 3)`` float64 rotation."""
    if up_axis == "Y":  # +90 deg about X: y -> z, z -> -y
        return torch.tensor([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64)


# ---------------------------------------------------------------------------------------------
# Config and result
# ---------------------------------------------------------------------------------------------
@dataclass
class RetargetConfig:
    """Retargeting fit settings."""

    fps: float = 30.0
    """Output frame rate (the BVH is resampled to it)."""
    shape_iters: int = 150
    """Adam iterations of the bone-length shape fit."""
    shape_prior: float = 1e-3
    """Weight of |betas|^2 in the shape fit (bone length errors in metres)."""
    pose_iters: int = 250
    """Adam iterations of the pose fit."""
    lr: float = 0.01
    """Adam learning rate of the pose fit (6D and translation) at its first iteration."""
    lr_final: float = 1e-4
    """Adam learning rate at the pose fit's last iteration (decayed geometrically from ``lr``).
    Adam's steps stay about ``lr`` long however small the gradient, so at a fixed rate every frame
    keeps stepping around its optimum on its own, which is frame-to-frame jitter: at 0.01 to the
    end, 250 iterations gave imported clips 2-5x the joint jerk of the BVH's own joints
    (docs/DECISIONS.md "Retargeting jitter"). ``lr_final = lr``: the fixed rate of earlier versions."""
    w_orient: float = 1e-3
    """Weight of the squared Frobenius distance to the corrected BVH global rotations."""
    w_prior: float = 1e-3
    """Weight pulling local rotations of joints without a BVH orientation toward zero."""
    w_smooth: float = 0.1
    """Weight of the squared joint acceleration (metres per frame^2)."""
    w_dir: float = 1.0
    """Weight of the scale-free bone-direction term: squared distance between the unit vectors
    from each mapped joint's nearest mapped ancestor to it, body vs BVH (times both weights)."""
    floor: FloorConfig = field(default_factory=FloorConfig)
    """Floor detection on the fitted toes."""


@dataclass
class RetargetResult:
    """A retargeted clip and its fit quality."""

    clip: AmassClip
    """The motion, AMASS layout, floor at z = 0 (``extra`` holds the per-frame residual)."""
    residual_cm: np.ndarray
    """(N,) mean joint distance to the BVH targets per frame, cm (position weights)."""
    direction_deg: np.ndarray
    """(N,) mean angle between body and BVH bone directions per frame, degrees."""
    direction_deg_chains: dict[str, np.ndarray]
    """Chain name (:data:`CHAINS`) -> (N,) the same mean over that chain's mapped bones; chains
    without a mapped bone are absent."""
    joints_w: np.ndarray
    """(N, 24, 3) fitted joints, world (floor at 0)."""
    targets_w: np.ndarray
    """(N, M, 3) BVH targets, world (same shift)."""


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------
def _project_so3(A: Tensor) -> Tensor:
    """Nearest rotation. ``(..., 3, 3) -> (..., 3, 3)``."""
    U, _, Vh = torch.linalg.svd(A)
    d = torch.det(U @ Vh)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    return U @ D @ Vh


def _min_rotation(a: Tensor, b: Tensor) -> Tensor:
    """Smallest rotation taking direction ``a`` to ``b``. ``(..., 3), (..., 3) -> (..., 3, 3)``."""
    a = torch.nn.functional.normalize(a, dim=-1)
    b = torch.nn.functional.normalize(b, dim=-1)
    v = torch.cross(a, b, dim=-1)
    s = v.norm(dim=-1, keepdim=True)
    c = (a * b).sum(-1, keepdim=True)
    ang = torch.atan2(s, c)
    axis = v / s.clamp_min(1e-12)
    return rot.axis_angle_to_matrix(axis * ang)


def _kabsch(a: Tensor, b: Tensor) -> Tensor:
    """Rotation Q minimizing sum |Q a_k - b_k|^2. ``(..., K, 3), (..., K, 3) -> (..., 3, 3)``."""
    H = b.transpose(-1, -2) @ a  # sum_k b_k a_k^T
    return _project_so3(H)


def _children(parents: tuple[int, ...]) -> dict[int, list[int]]:
    ch: dict[int, list[int]] = {j: [] for j in range(len(parents))}
    for j, p in enumerate(parents):
        if p >= 0:
            ch[p].append(j)
    return ch


def _first_mapped(j: int, mapped: set[int], children: dict[int, list[int]]) -> list[int]:
    """The nearest mapped descendant along each child branch of ``j``."""
    out = []
    for c in children[j]:
        stack = [c]
        while stack:
            k = stack.pop(0)
            if k in mapped:
                out.append(k)
            else:
                stack.extend(children[k])
    return out


def init_global_rotations(rest: Tensor, targets: Tensor, mapped: list[int]) -> Tensor:
    """Analytic per-frame global orientations of the 22 body joints.

    ``rest (22, 3)`` rest joints, ``targets (N, M, 3)`` world positions of the ``mapped`` SMPL
    joints -> ``G (N, 22, 3, 3)``. Each joint rotates its parent's frame by the smallest rotation
    (Kabsch for several branches) that points its rest bones at the mapped descendants.
    """
    parents = PARENTS[:NUM_BODY_JOINTS]
    children = _children(parents)
    mset = set(mapped)
    col = {j: k for k, j in enumerate(mapped)}
    n = targets.shape[0]
    eye = torch.eye(3, dtype=targets.dtype).expand(n, 3, 3)
    G: list[Tensor | None] = [None] * NUM_BODY_JOINTS
    P: list[Tensor | None] = [None] * NUM_BODY_JOINTS  # posed position estimate
    for j in range(NUM_BODY_JOINTS):
        p = parents[j]
        Gp = eye if p < 0 else G[p]
        if j in mset:
            P[j] = targets[:, col[j]]
        else:
            P[j] = P[p] + (Gp @ (rest[j] - rest[p])[:, None])[..., 0]
        desc = _first_mapped(j, mset, children)
        if not desc:
            G[j] = Gp
            continue
        a = torch.stack([(Gp @ (rest[d] - rest[j])[:, None])[..., 0] for d in desc], -2)
        b = torch.stack([targets[:, col[d]] - P[j] for d in desc], -2)
        Q = _min_rotation(a[:, 0], b[:, 0]) if len(desc) == 1 else _kabsch(a, b)
        G[j] = Q @ Gp
    return torch.stack(G, -3)  # type: ignore[arg-type]


def planted_frames(ankle_w: np.ndarray, toe_w: np.ndarray, fps: float) -> np.ndarray:
    """The frames where a foot is planted: ``ankle_w (N, 3)``, ``toe_w (N, 3)`` world positions
    (Z up, m) -> ``(N,)`` bool, both joints slower than :data:`PLANTED_SPEED` and the toe within
    :data:`PLANTED_HEIGHT` of the clip's toe floor (its 5th-percentile height)."""
    x = np.stack([ankle_w, toe_w], 1).astype(np.float64)  # (N, 2, 3)
    slow = (joint_speeds(x, fps) < PLANTED_SPEED).all(1)
    z = x[:, 1, 2]
    return slow & (z - np.percentile(z, 5) < PLANTED_HEIGHT)


def flat_foot_rotations(ankle_w: Tensor, toe_w: Tensor, rest_ankle: Tensor, rest_toe: Tensor) -> Tensor:
    """Global rotations of a flat foot under the BVH foot's heading: ``ankle_w (N, 3)``, ``toe_w
    (N, 3)`` world positions (Z up), ``rest_ankle (3,)``, ``rest_toe (3,)`` the body model's rest
    joints (its Y-up body frame, sole level) -> ``(N, 3, 3)``: each maps the rest frame's up (+Y)
    to the world's (+Z) and the rest foot's heading (ankle to toe on the ground) to the BVH's."""
    h_r = rest_toe - rest_ankle
    h_r = torch.nn.functional.normalize(torch.stack([h_r[0], torch.zeros_like(h_r[1]), h_r[2]]), dim=-1)
    up_r = torch.tensor([0.0, 1.0, 0.0], dtype=h_r.dtype)
    B_r = torch.stack([h_r, up_r, torch.linalg.cross(h_r, up_r)], -1)  # (3, 3) columns
    h_w = toe_w - ankle_w
    h_w = torch.nn.functional.normalize(torch.stack([h_w[:, 0], h_w[:, 1], torch.zeros_like(h_w[:, 2])], -1), dim=-1)
    up_w = torch.tensor([0.0, 0.0, 1.0], dtype=h_w.dtype).expand_as(h_w)
    B_w = torch.stack([h_w, up_w, torch.linalg.cross(h_w, up_w, dim=-1)], -1)  # (N, 3, 3)
    return B_w @ B_r.T


def flat_foot_corrections(targets: Tensor, Rb: Tensor, rest: Tensor, col: dict[int, int],
                          orient_src: dict[int, int], fps: float) -> tuple[dict[int, Tensor], set[int]]:
    """The rest-offset corrections of ``flat_feet`` (module docstring, step 3): ``targets (N, M,
    3)`` the mapped world targets, ``Rb (N, Jb, 3, 3)`` the BVH's global rotations, ``rest (22,
    3)`` the body's rest joints, ``col`` SMPL joint -> target column, ``orient_src`` SMPL joint ->
    BVH joint of its orientation -> ``({joint: C (3, 3)}`` for the ankles and toes of the feet
    with enough planted frames, ``{toe}`` of every foot whose position no longer pulls its pitch).
    On the planted frames (:func:`planted_frames`) the ankle's and toe's global rotations are
    those of a flat foot (:func:`flat_foot_rotations`), so each correction is the rotation nearest
    to the mean of ``Rb^T G_flat`` there."""
    C: dict[int, Tensor] = {}
    loose: set[int] = set()
    for a, f in FOOT_PAIRS:
        if a not in orient_src or a not in col or f not in col:
            continue
        loose.add(f)
        ankle, toe = targets[:, col[a]], targets[:, col[f]]  # (N, 3)
        m = torch.as_tensor(planted_frames(ankle.numpy(), toe.numpy(), fps))
        if int(m.sum()) < PLANTED_MIN_FRAMES:
            continue
        G_flat = flat_foot_rotations(ankle[m], toe[m], rest[a], rest[f])  # (P, 3, 3)
        for j in (a, f):
            if j in orient_src:
                C[j] = _project_so3((Rb[m, orient_src[j]].transpose(-1, -2) @ G_flat).sum(0))
    return C, loose


def local_from_global(G: Tensor) -> Tensor:
    """``(..., 22, 3, 3)`` global -> local rotations (``L_j = G_parent^T G_j``)."""
    parents = PARENTS[:NUM_BODY_JOINTS]
    L = [G[..., 0, :, :]] + [G[..., p, :, :].transpose(-1, -2) @ G[..., j, :, :]
                             for j, p in enumerate(parents) if p >= 0]
    return torch.stack(L, -3)


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------
def bvh_world(bvh: Bvh, mapping: JointMapping, fps: float) -> tuple[Tensor, Tensor]:
    """BVH joints in the metric Z-up world at ``fps``: ``(pos (N, Jb, 3), R_global (N, Jb, 3, 3))``."""
    pos, Rg = bvh_positions(bvh)
    M = axes_to_zup(mapping.up_axis)
    pos = (M @ pos[..., None])[..., 0] * mapping.units_to_m
    Rg = M @ Rg
    if abs(bvh.fps - fps) > 1e-3:
        pos = resample_linear(pos, bvh.fps, fps)
        Rg = resample_rotations(Rg, bvh.fps, fps)
    return pos, Rg


def _targets(pos: Tensor, bvh: Bvh, mapping: JointMapping) -> Tensor:
    """``(N, Jb, 3) -> (N, M, 3)`` mapped target positions."""
    cols = []
    for t in mapping.targets:
        cols.append(sum(w * pos[:, bvh.joint_index(n)] for n, w in t.blend.items()))
    return torch.stack(cols, 1)


def mapped_bones(mapping: JointMapping) -> list[tuple[int, int, float]]:
    """``(joint, nearest mapped ancestor, weight)`` for every mapped non-root joint (SMPL ids)."""
    col = {t.smpl: t.weight for t in mapping.targets}
    out = []
    for j in col:
        p = PARENTS[j]
        while p >= 0 and p not in col:
            p = PARENTS[p]
        if p >= 0:
            out.append((j, p, min(col[j], col[p])))
    return out


def fit_shape(body_model: Any, targets: Tensor, mapping: JointMapping, cfg: RetargetConfig) -> Tensor:
    """Betas ``(B,)`` matching the median mapped bone lengths of ``targets (N, M, 3)``."""
    mapped = [t.smpl for t in mapping.targets]
    col = {j: k for k, j in enumerate(mapped)}
    pairs, lengths, weights = [], [], []
    for j, p, wb in mapped_bones(mapping):
        L = (targets[:, col[j]] - targets[:, col[p]]).norm(dim=-1).median()
        pairs.append((j, p))
        lengths.append(L)
        weights.append(wb)
    dtype = body_model.v_template.dtype
    betas = torch.zeros(body_model.num_betas, dtype=dtype, requires_grad=True)
    if not pairs:
        return betas.detach()
    jj = torch.tensor([a for a, _ in pairs])
    pp = torch.tensor([b for _, b in pairs])
    L_t = torch.stack(lengths).to(dtype)
    W = torch.tensor(weights, dtype=dtype)
    opt = torch.optim.Adam([betas], lr=0.05)
    for _ in range(cfg.shape_iters):
        opt.zero_grad()
        rest = body_model.rest_joints(betas)
        L = (rest[jj] - rest[pp]).norm(dim=-1)
        loss = (W * (L - L_t) ** 2).sum() + cfg.shape_prior * (betas ** 2).sum()
        loss.backward()
        opt.step()
    return betas.detach()


def retarget(bvh: Bvh, mapping: JointMapping, body_model: Any, cfg: RetargetConfig | None = None,
             path: str | Path = "<bvh>") -> RetargetResult:
    """Fit the body model to one BVH clip (see the module docstring; ``cfg`` None: the defaults)."""
    cfg = RetargetConfig() if cfg is None else cfg
    mapping.check(bvh, path)
    dtype = body_model.v_template.dtype
    pos64, Rb64 = bvh_world(bvh, mapping, cfg.fps)
    targets = _targets(pos64, bvh, mapping).to(dtype)  # (N, M, 3)
    n = targets.shape[0]
    mapped = [t.smpl for t in mapping.targets]
    wpos = torch.tensor([t.weight for t in mapping.targets], dtype=dtype)

    betas = fit_shape(body_model, targets, mapping, cfg)
    with torch.no_grad():
        rest = body_model.rest_joints(betas)[:NUM_BODY_JOINTS]
    G0 = init_global_rotations(rest.double(), targets.double(), mapped)  # (N, 22, 3, 3)

    # Fixed per-joint rest-offset corrections C_j: G_j ~ R_bvh_j C_j.
    children = _children(PARENTS[:NUM_BODY_JOINTS])
    mset = set(mapped)
    orient_src = {t.smpl: bvh.joint_index(t.orient) for t in mapping.targets if t.orient}
    C: dict[int, Tensor] = {}
    for j in range(NUM_BODY_JOINTS):
        if j not in orient_src:
            continue
        if _first_mapped(j, mset, children):
            Rb = Rb64[:, orient_src[j]]
            C[j] = _project_so3((Rb.transpose(-1, -2) @ G0[:, j]).sum(0))
        elif mapping.end_correction == "root" and 0 in C:  # not observed: the root's correction
            C[j] = C[0]
        else:  # orientation not observed by positions: its parent's correction
            p = PARENTS[j]
            while p >= 0 and p not in C:
                p = PARENTS[p]
            if p >= 0:
                C[j] = C[p]
    col = {j: k for k, j in enumerate(mapped)}
    loose: set[int] = set()  # toes whose positions no longer pull the foot
    if mapping.flat_feet:
        flat_C, loose = flat_foot_corrections(targets.double(), Rb64, rest.double(), col, orient_src, cfg.fps)
        C.update(flat_C)
        for f in loose:
            wpos[col[f]] = 0.0
    oj = sorted(C)
    O_t = torch.stack([Rb64[:, orient_src[j]] @ C[j] for j in oj], 1)  # (N, |oj|, 3, 3)
    G_ws = G0.clone()
    for k, j in enumerate(oj):
        G_ws[:, j] = O_t[:, k]
    L0 = local_from_global(G_ws).to(dtype)
    O_t = O_t.to(dtype)
    free = [j for j in range(1, NUM_BODY_JOINTS) if j not in C]

    d6 = rot.matrix_to_rot6d(L0).clone().requires_grad_(True)
    with torch.no_grad():
        eye = torch.eye(3, dtype=dtype)
        j0 = body_model(betas, L0[:, 0], L0[:, 1:], torch.zeros(n, 3, dtype=dtype), return_vertices=False).joints
        transl0 = targets[:, mapped.index(0)] - j0[:, 0]
    transl = transl0.clone().requires_grad_(True)
    opt = torch.optim.Adam([d6, transl], lr=cfg.lr)
    oj_t = torch.tensor(oj, dtype=torch.long)
    mp_t = torch.tensor(mapped, dtype=torch.long)
    bones = mapped_bones(mapping)
    bj = torch.tensor([b[0] for b in bones], dtype=torch.long)
    bp = torch.tensor([b[1] for b in bones], dtype=torch.long)
    bw = torch.tensor([0.0 if b[0] in loose else b[2] for b in bones], dtype=dtype)
    dir_t = torch.nn.functional.normalize(targets[:, [col[b[0]] for b in bones]]
                                          - targets[:, [col[b[1]] for b in bones]], dim=-1)

    def objective() -> tuple[Tensor, Tensor]:
        R = rot.rot6d_to_matrix(d6)
        out = body_model(betas, R[:, 0], R[:, 1:], transl, return_vertices=False)
        J = out.joints
        err = ((J[:, mp_t] - targets) ** 2).sum(-1)  # (N, M)
        loss = (err * wpos).sum() / n
        if bones and cfg.w_dir > 0:
            d = torch.nn.functional.normalize(J[:, bj] - J[:, bp], dim=-1)
            loss = loss + cfg.w_dir * ((((d - dir_t) ** 2).sum(-1)) * bw).sum() / n
        if oj:
            loss = loss + cfg.w_orient * ((out.R_global[:, oj_t] - O_t) ** 2).sum() / n
        if free:
            loss = loss + cfg.w_prior * ((R[:, free] - eye) ** 2).sum() / n
        if n >= 3 and cfg.w_smooth > 0:
            acc = J[2:, :NUM_BODY_JOINTS] - 2 * J[1:-1, :NUM_BODY_JOINTS] + J[:-2, :NUM_BODY_JOINTS]
            loss = loss + cfg.w_smooth * (acc ** 2).sum() / n
        return loss, J

    decay = (cfg.lr_final / cfg.lr) ** (1.0 / max(cfg.pose_iters - 1, 1))
    for it in range(cfg.pose_iters):
        for group in opt.param_groups:
            group["lr"] = cfg.lr * decay ** it
        opt.zero_grad()
        loss, _ = objective()
        loss.backward()
        opt.step()

    with torch.no_grad():
        R = rot.rot6d_to_matrix(d6)
        out = body_model(betas, R[:, 0], R[:, 1:], transl, return_vertices=False)
        J = out.joints.double()
        resid_cm = ((J[:, mp_t] - targets.double()).norm(dim=-1) * wpos.double()).sum(-1) / wpos.double().sum() * 100
        d = torch.nn.functional.normalize(J[:, bj] - J[:, bp], dim=-1)
        cosang = (d * dir_t.double()).sum(-1).clamp(-1, 1)
        ang_deg = torch.rad2deg(torch.acos(cosang))  # (N, bones)
        dir_deg = ang_deg.mean(-1) if bones else torch.zeros(n, dtype=torch.float64)
        chain_of = {JOINT_INDEX[j]: c for c, joints in CHAINS.items() for j in joints}
        dir_chains = {}
        for c in CHAINS:
            cols = [k for k, b in enumerate(bones) if chain_of.get(b[0]) == c]
            if cols:
                dir_chains[c] = ang_deg[:, cols].mean(-1).numpy()
        if not torch.isfinite(resid_cm).all():
            raise InputError(path, "retargeting diverged (non-finite result)")
        sole = sole_offset(body_model, betas)
        floor_z, _ = estimate_floor(J[:, list(TOE_JOINTS)].numpy(), cfg.fps, sole, cfg.floor,
                                    root_z=J[:, 0, 2].numpy())
        shift = torch.tensor([0.0, 0.0, floor_z], dtype=torch.float64)
        contacts = foot_contacts((J - shift)[:, :NUM_BODY_JOINTS].numpy(), cfg.fps, sole, cfg.floor)
        aa = rot.matrix_to_axis_angle(R.double())  # (N, 22, 3)
        poses = torch.zeros(n, 72, dtype=torch.float64)
        poses[:, :66] = aa.reshape(n, 66)
        trans = transl.double() - shift
    resid = resid_cm.numpy()
    clip = AmassClip(poses.numpy(), trans.numpy(), betas.double().numpy(), "neutral", cfg.fps,
                     {"retarget_residual_cm": resid.astype(np.float32),
                      "body_model": np.array(str(getattr(body_model, "kind", "standin"))),
                      "contacts": contacts})
    return RetargetResult(clip, resid, dir_deg.numpy(), dir_chains, (J - shift).numpy(),
                          (targets.double() - shift).numpy())


def config_to_dict(cfg: RetargetConfig) -> dict[str, Any]:
    return asdict(cfg)
