"""The licence-free stand-in body model, generated from published anthropometry.

The body is built in SMPL's body frame (Y up, facing +Z, the body's left on +X, T-pose) with
the floor at ``y = FLOOR_Y`` for every shape. Proportions are Drillis & Contini fractions of the
height ``H`` (see ``docs/FORMATS.md`` section 8), the pelvis sits ~0.545 H above the floor as in
SMPL. The mesh is a set of closed components (torso, neck, head with nose, eyes and ears, and per
side a leg, a foot, an arm ending in a hand, a thumb), one triangle mesh in all.

Every joint owns a *ring*: one cross-section of a tube (torso, neck, leg, foot, arm) whose vertex
mean is the joint by construction, for every shape. ``J_regressor`` averages each joint's ring,
so ``J_regressor @ v_template`` is exactly the designed rest joints (:func:`design_joints`) and
joints follow the shape space through the regressor. Skinning weights are per ring: a tube
segment belongs to its proximal joint and blends smoothly (smoothstep) into the next joint over
a window about its local radius.

Shape space, built as SMPL's is (a PCA of bodies about the template): the body distribution is
the 10 anthropometric factors of :data:`FACTORS` drawn independently, each Gaussian with the
stated mean and standard deviation. Bodies are generated from the factors (nearly linearly: the
part of sampled bodies' offsets outside the linearized span is ~1e-5 of their variance), so the
distribution of vertex offsets from the template is the Gaussian ``N(0, D D^T)`` where
``D (3V, 10)`` holds the derivatives of the vertices with respect to each factor's z-score
(central differences). Its PCA is exact and needs no Monte Carlo: with the SVD
``D = U S W^T``, component ``k`` is ``U[:, k] S[k]`` (an eigenvector of the offset covariance
scaled by the square root of its eigenvalue ``S[k]^2``), ordered by variance. Hence the
components are orthogonal in vertex space with decreasing norms, betas ~ N(0, I) reproduce the
factor distribution exactly (to first order), and one unit of ``beta_k`` moves the factor z-scores
by ``W[:, k]`` (stored as ``component_factors[k]``; signs chosen so that each component's
largest loading is positive). A consequence worth knowing: no single beta moves any linear
measurement of the body by more than one standard deviation of that measurement. The template
(betas = 0) is the mean-factor body, and ``J_regressor`` still averages each joint's ring, so
regressed joints are the designed joints of the corresponding (linearized) factor values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from smartmocap.body.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS
from smartmocap.errors import InputError

FLOOR_Y = -1.15
"""Height of the floor (sole of the feet) in the body frame, for every shape."""

# (name, mean, standard deviation) of the body distribution the shape space is the PCA of: the
# factors are independent Gaussians. "height" is the body scale H in metres (every length is a
# fraction of it; sd 7 cm, about an adult population's), "belly" is metres of extra abdomen depth,
# the rest are multipliers of the corresponding proportion of H (so they vary independently of
# height): girth 10 %, shoulder and hip width 6 %, arm, leg and torso length 4 %, head size 5 %,
# foot length 6 %. Leg and torso length add to the stature on top of H.
FACTORS: tuple[tuple[str, float, float], ...] = (
    ("height", 1.70, 0.07),
    ("girth", 1.0, 0.10),
    ("shoulder_width", 1.0, 0.06),
    ("hip_width", 1.0, 0.06),
    ("arm_length", 1.0, 0.04),
    ("leg_length", 1.0, 0.04),
    ("torso_length", 1.0, 0.04),
    ("head_size", 1.0, 0.05),
    ("foot_length", 1.0, 0.06),
    ("belly", 0.0, 0.025),
)
NUM_FACTORS = len(FACTORS)
LANDMARK_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_big_toe", "left_small_toe",
    "left_heel", "right_big_toe", "right_small_toe", "right_heel",
)


@dataclass
class StandinConfig:
    """Settings of the stand-in generator (:func:`generate_standin`). The body itself is fixed:
    its proportions by the design and its shape distribution by :data:`FACTORS`."""

    step: float = 0.01
    """Central-difference step, in standard deviations of each factor, of the derivatives of the
    vertices that the shape space is the PCA of (``factor_jacobian``); the shipped model uses 0.01."""

    def validate(self) -> None:
        """:class:`~smartmocap.errors.InputError` naming the field when a setting is out of range."""
        if not 0 < self.step <= 1:
            raise InputError(None, f"step must be in (0, 1] standard deviations (got {self.step})")


def mean_factors() -> np.ndarray:
    """The mean body's factor values, ``(10,)``."""
    return np.array([m for _, m, _ in FACTORS], dtype=np.float64)


def _p(f: np.ndarray) -> dict[str, float]:
    return {name: float(v) for (name, _, _), v in zip(FACTORS, f)}


# ---------------------------------------------------------------------------------------------
# Skeleton
# ---------------------------------------------------------------------------------------------
def _left_joints(f: np.ndarray) -> dict[str, np.ndarray]:
    """Designed joints of the centre line and the left side, metres, body frame."""
    p = _p(f)
    H = p["height"]
    leg, torso, arm = p["leg_length"], p["torso_length"], p["arm_length"]
    sw, hw, foot = p["shoulder_width"], p["hip_width"], p["foot_length"]
    y0 = FLOOR_Y
    hip_y = y0 + 0.500 * H * leg  # hip joint centres (Drillis: trochanter 0.530 H)

    def up(frac: float) -> float:  # trunk heights, measured from the hip joints
        return hip_y + frac * H * torso

    shoulder_x = 0.105 * H * sw
    shoulder_y = up(0.315)
    elbow_x = shoulder_x + 0.186 * H * arm
    wrist_x = elbow_x + 0.146 * H * arm
    ankle_z = -0.018 * H
    J = {
        "pelvis": (0.0, up(0.045), 0.0),
        "left_hip": (0.050 * H * hw, hip_y, 0.0),
        "spine1": (0.0, up(0.112), -0.006 * H),
        "left_knee": (0.054 * H * hw, y0 + 0.285 * H * leg, 0.006 * H),
        "spine2": (0.0, up(0.188), -0.003 * H),
        "left_ankle": (0.051 * H * hw, y0 + 0.039 * H * leg, ankle_z),
        "spine3": (0.0, up(0.224), 0.006 * H),
        "left_foot": (0.051 * H * hw + 0.012 * H, y0 + 0.015 * H, ankle_z + 0.105 * H * foot - 0.030 * H * foot),
        "neck": (0.0, up(0.346), -0.012 * H),
        "left_collar": (0.045 * H * sw, up(0.290), -0.006 * H),
        "head": (0.0, up(0.346) + 0.049 * H, 0.006 * H),
        "left_shoulder": (shoulder_x, shoulder_y, -0.012 * H),
        "left_elbow": (elbow_x, shoulder_y - 0.006 * H, -0.018 * H),
        "left_wrist": (wrist_x, shoulder_y - 0.004 * H, -0.018 * H),
        "left_hand": (wrist_x + 0.048 * H * arm, shoulder_y - 0.006 * H, -0.018 * H),
    }
    return {k: np.array(v, dtype=np.float64) for k, v in J.items()}


def _mirror_name(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


def design_joints(factors: np.ndarray | None = None) -> np.ndarray:
    """The designed rest joints ``(24, 3)`` (SMPL order) of the body with these factor values."""
    f = mean_factors() if factors is None else np.asarray(factors, dtype=np.float64)
    L = _left_joints(f)
    out = np.zeros((NUM_JOINTS, 3))
    for name in JOINT_NAMES:
        if name in L:
            out[JOINT_INDEX[name]] = L[name]
        else:
            out[JOINT_INDEX[name]] = L[_mirror_name(name)] * np.array([-1.0, 1.0, 1.0])
    return out


# ---------------------------------------------------------------------------------------------
# Mesh building blocks
# ---------------------------------------------------------------------------------------------
@dataclass
class _Part:
    """One closed component: vertices, faces, per-vertex weights, joint rings, named points."""

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray  # (n, 24)
    rings: dict[int, np.ndarray] = field(default_factory=dict)  # joint -> local vertex ids
    points: dict[str, int] = field(default_factory=dict)  # landmark -> local vertex id


@dataclass
class _Station:
    """A key cross-section of a tube."""

    center: np.ndarray  # (3,)
    a: float  # half-size along the frame's u axis
    b: float  # half-size along the frame's w axis
    joint: int | None = None  # this station is joint ``joint``'s ring
    front: float = 0.0  # extra bulge towards +w (e.g. belly), removed from the ring mean


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _onehot(j: int) -> np.ndarray:
    e = np.zeros(NUM_JOINTS)
    e[j] = 1.0
    return e


def _tube(stations: list[_Station], segs: list[int], n_around: int, ref_u: np.ndarray,
          pre_owner: int, caps: tuple[float, float], n_cap: int = 4, exponent: float = 2.0,
          blend: float = 0.8) -> _Part:
    """A closed tube through ``stations``.

    ``segs[i]`` rings are inserted between stations i and i+1 (fixed counts, so the topology
    does not depend on the shape); cross-sections are (super)ellipses in the frame
    ``u = ref_u`` orthogonalized against the path direction, ``w = d x u``. Both ends are
    closed by rounded caps of length ``caps * min(a, b)``. Ring vertex means lie on the path.
    """
    C = np.array([s.center for s in stations])
    seglen = np.linalg.norm(np.diff(C, axis=0), axis=1)
    s_key = np.concatenate([[0.0], np.cumsum(seglen)])
    # ring parameters along the arc length
    s_list: list[float] = []
    for i, n in enumerate(segs):
        s_list.extend(np.linspace(s_key[i], s_key[i + 1], n + 1, endpoint=False).tolist())
    s_list.append(float(s_key[-1]))
    s = np.array(s_list)
    key_idx = [int(np.argmin(np.abs(s - sk))) for sk in s_key]
    ia = PchipInterpolator(s_key, [st.a for st in stations])
    ib = PchipInterpolator(s_key, [st.b for st in stations])
    ifr = PchipInterpolator(s_key, [st.front for st in stations])
    a, b, fr = ia(s), ib(s), ifr(s)
    for k, st in zip(key_idx, stations):  # exact values on key rings
        a[k], b[k], fr[k] = st.a, st.b, st.front
    seg_of = np.clip(np.searchsorted(s_key, s, side="right") - 1, 0, len(stations) - 2)
    t = (s - s_key[seg_of]) / np.maximum(seglen[seg_of], 1e-12)
    centers = C[seg_of] + t[:, None] * (C[seg_of + 1] - C[seg_of])
    centers[key_idx] = C
    seg_dirs = np.diff(C, axis=0) / np.maximum(seglen, 1e-12)[:, None]
    dirs = seg_dirs[seg_of].copy()
    for i, k in enumerate(key_idx[1:-1], start=1):  # corners: mean direction
        d = seg_dirs[i - 1] + seg_dirs[i]
        dirs[k] = d / np.linalg.norm(d)

    theta = 2.0 * np.pi * np.arange(n_around) / n_around
    cs, sn = np.cos(theta), np.sin(theta)
    ce = np.sign(cs) * np.abs(cs) ** (2.0 / exponent)
    se = np.sign(sn) * np.abs(sn) ** (2.0 / exponent)

    def frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = ref_u - np.dot(ref_u, d) * d
        u = u / np.linalg.norm(u)
        return u, np.cross(d, u)

    def ring(c: np.ndarray, d: np.ndarray, ra: float, rb: float, front: float) -> np.ndarray:
        u, w = frame(d)
        off = ra * ce[:, None] * u + rb * se[:, None] * w
        off = off + front * (np.clip(sn, 0, None) ** 2)[:, None] * w
        off = off - off.mean(axis=0)  # the ring's vertex mean is exactly the centre
        return c + off

    rings = [ring(centers[i], dirs[i], a[i], b[i], fr[i]) for i in range(len(s))]
    ring_s = list(s)
    # rounded caps: extra shrinking rings and a pole at each end
    phis = np.linspace(0.0, np.pi / 2, n_cap + 2)[1:-1]
    start_caps, end_caps = [], []
    for end, sign in ((0, -1.0), (len(s) - 1, 1.0)):
        L = (caps[0] if end == 0 else caps[1]) * min(a[end], b[end])
        d = dirs[end]
        rr = []
        for phi in phis:
            c = centers[end] + sign * d * L * np.sin(phi)
            rr.append(ring(c, d, a[end] * np.cos(phi), b[end] * np.cos(phi), fr[end] * np.cos(phi)))
        pole = centers[end] + sign * d * L
        (start_caps if end == 0 else end_caps).append((rr, pole, s[end] + sign * L))
    (rr0, pole0, sp0), (rr1, pole1, sp1) = start_caps[0], end_caps[0]
    all_rings = rr0[::-1] + rings + rr1
    all_s = [s[0] - 0.0] * len(rr0) + ring_s + [s[-1]] * len(rr1)
    n_r = len(all_rings)
    verts = np.concatenate([np.array([pole0])] + all_rings + [np.array([pole1])], axis=0)
    vs = np.concatenate([[sp0], np.repeat(all_s, n_around), [sp1]])
    faces = _capped_ring_faces(n_r, n_around)
    base = lambda r: 1 + r * n_around  # noqa: E731  (first vertex of ring r)

    # skinning weights along the arc length
    W = np.tile(_onehot(pre_owner), (len(verts), 1))
    joint_keys = [(k, st) for k, st in zip(range(len(stations)), stations) if st.joint is not None]
    for ki, st in joint_keys:
        r_local = min(st.a, st.b)
        width = blend * r_local
        neigh = [abs(s_key[ki] - s_key[kj]) for kj, _ in joint_keys if kj != ki] or [np.inf]
        width = min(width, 0.45 * min(neigh))
        tt = _smoothstep((vs - s_key[ki]) / (2.0 * width) + 0.5)[:, None]
        W = (1.0 - tt) * W + tt * _onehot(st.joint)
    part_rings = {}
    n_cap_start = len(rr0)
    for ki, st in joint_keys:
        r = n_cap_start + key_idx[ki]
        part_rings[st.joint] = np.arange(base(r), base(r) + n_around)
    return _Part(verts, faces, W, part_rings)


def _ellipsoid(center: np.ndarray, axes: np.ndarray, owner: int, n_lat: int = 8, n_lon: int = 12,
               R: np.ndarray | None = None) -> _Part:
    """A closed UV ellipsoid, poles along the local y axis; ``R`` rotates the local frame."""
    R = np.eye(3) if R is None else R
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 2)[1:-1]
    lon = 2.0 * np.pi * np.arange(n_lon) / n_lon
    pts = [np.array([0.0, -1.0, 0.0])]
    for la in lat:
        for lo in lon:
            pts.append(np.array([np.cos(la) * np.cos(lo), np.sin(la), np.cos(la) * np.sin(lo)]))
    pts.append(np.array([0.0, 1.0, 0.0]))
    verts = center + (np.array(pts) * axes) @ R.T
    faces = _capped_ring_faces(n_lat, n_lon, flip=True)  # the UV sphere's rings run the other way
    return _Part(verts, faces, np.tile(_onehot(owner), (len(verts), 1)))


def _capped_ring_faces(n_rings: int, n_around: int, flip: bool = False) -> np.ndarray:
    """Triangles of a closed surface laid out as ``[pole0, ring 0, ..., ring n-1, pole1]``
    (``n_around`` vertices per ring): a fan at each pole, two triangles per ring-strip quad.
    ``flip`` reverses the winding (for rings running the other way round the axis).
    ``-> (F, 3)`` int64, ordered per angular step ``k``: first fan, strips, last fan."""
    last = 1 + n_rings * n_around
    base = lambda r: 1 + r * n_around  # noqa: E731
    faces = []
    for k in range(n_around):
        k1 = (k + 1) % n_around
        strip = []
        for r in range(n_rings - 1):
            a0, a1, b0, b1 = base(r) + k, base(r) + k1, base(r + 1) + k, base(r + 1) + k1
            strip += [(a0, a1, b1), (a0, b1, b0)]
        fans = [(0, base(0) + k1, base(0) + k), (last, base(n_rings - 1) + k, base(n_rings - 1) + k1)]
        if flip:  # swap the last two corners; keep each quad's two triangles in outward order
            fans = [(a, c, b) for a, b, c in fans]
            strip = [(a, c, b) for pair in zip(strip[1::2], strip[0::2]) for a, b, c in pair]
        faces += [fans[0], *strip, fans[1]]
    return np.array(faces, dtype=np.int64)


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _outward(part: _Part) -> _Part:
    if _signed_volume(part.vertices, part.faces) < 0:
        part.faces = part.faces[:, ::-1].copy()
    return part


# ---------------------------------------------------------------------------------------------
# The body
# ---------------------------------------------------------------------------------------------
_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_JI = JOINT_INDEX
# local frames of small ellipsoids whose +y pole is a landmark
_Y_TO_Z = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)  # local +y -> +z
_Y_TO_X = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], dtype=float)  # local +y -> +x


def _centre_parts(f: np.ndarray) -> list[_Part]:
    p = _p(f)
    H, g, sw, hw, hs = p["height"], p["girth"], p["shoulder_width"], p["hip_width"], p["head_size"]
    J = _left_joints(f)
    hip_y = J["left_hip"][1]
    ht = H * p["torso_length"]

    def at(frac: float, z: float) -> np.ndarray:
        return np.array([0.0, hip_y + frac * ht, z])

    belly = p["belly"]
    torso = [
        _Station(at(-0.045, 0.004 * H), 0.080 * H * hw * g, 0.048 * H * g),
        _Station(at(0.0, 0.003 * H), 0.094 * H * hw * g, 0.056 * H * g),
        _Station(J["pelvis"], 0.093 * H * hw * g, 0.057 * H * g, joint=_JI["pelvis"], front=0.3 * belly),
        _Station(J["spine1"], 0.079 * H * g, 0.050 * H * g, joint=_JI["spine1"], front=belly),
        _Station(J["spine2"], 0.083 * H * g, 0.053 * H * g, joint=_JI["spine2"], front=0.6 * belly),
        _Station(J["spine3"], 0.087 * H * g * (0.5 + 0.5 * sw), 0.058 * H * g, joint=_JI["spine3"]),
        _Station(at(0.270, 0.002 * H), 0.090 * H * g * sw, 0.056 * H * g),
        _Station(at(0.300, -0.004 * H), 0.086 * H * sw * (0.5 + 0.5 * g), 0.047 * H * g),
        _Station(at(0.322, -0.008 * H), 0.060 * H * sw, 0.036 * H * g),
    ]
    parts = [_tube(torso, [4, 3, 5, 5, 3, 4, 3, 2], 36, _X, _JI["pelvis"], (0.6, 0.5),
                   exponent=2.4, blend=0.5)]
    neck = [
        _Station(at(0.300, -0.012 * H), 0.034 * H * g, 0.034 * H * g),
        _Station(J["neck"], 0.030 * H * g, 0.033 * H * g, joint=_JI["neck"]),
        _Station(J["head"], 0.032 * H * g, 0.036 * H * g, joint=_JI["head"]),
        _Station(J["head"] + np.array([0.0, 0.02 * H, 0.004 * H]), 0.030 * H, 0.034 * H),
    ]
    parts.append(_tube(neck, [3, 4, 2], 20, _X, _JI["spine3"], (0.3, 0.5), blend=0.6))
    # head: skull, jaw, nose, eyes, ears; scaled about the head joint by head_size
    hj = J["head"]
    hc = hj + hs * np.array([0.0, 0.041 * H, 0.012 * H])
    head = _ellipsoid(hc, hs * H * np.array([0.046, 0.064, 0.058]), _JI["head"], 18, 28)
    jaw = _ellipsoid(hj + hs * np.array([0.0, 0.022 * H, 0.020 * H]), hs * H * np.array([0.034, 0.026, 0.030]),
                     _JI["head"], 8, 16)
    front = hc[2] + 0.058 * H * hs
    eye_y = hc[1]
    nose = _ellipsoid(np.array([0.0, eye_y - 0.024 * H * hs, front - 0.004 * H * hs]),
                      hs * H * np.array([0.009, 0.012, 0.016]), _JI["head"], 6, 10, R=_Y_TO_Z)
    # nose tip: the local +y pole (the last vertex), rotated to +z
    nose.points["nose"] = len(nose.vertices) - 1
    parts += [_outward(head), _outward(jaw), _outward(nose)]
    return parts


def _left_parts(f: np.ndarray) -> list[_Part]:
    p = _p(f)
    H, g, hs, foot = p["height"], p["girth"], p["head_size"], p["foot_length"]
    J = _left_joints(f)
    JI = _JI
    # leg
    hip, knee, ankle = J["left_hip"], J["left_knee"], J["left_ankle"]
    leg = [
        _Station(hip + np.array([-0.004 * H, 0.04 * H, 0.0]), 0.050 * H * g, 0.054 * H * g),
        _Station(hip, 0.052 * H * g, 0.055 * H * g, joint=JI["left_hip"]),
        _Station(hip + 0.45 * (knee - hip), 0.043 * H * g, 0.046 * H * g),
        _Station(hip + 0.82 * (knee - hip), 0.034 * H * g, 0.035 * H * g),
        _Station(knee, 0.031 * H * g, 0.032 * H * g, joint=JI["left_knee"]),
        _Station(knee + 0.30 * (ankle - knee) + np.array([0.0, 0.0, -0.004 * H]), 0.033 * H * g, 0.036 * H * g),
        _Station(knee + 0.75 * (ankle - knee), 0.022 * H * g, 0.024 * H * g),
        _Station(ankle, 0.019 * H * g, 0.022 * H * g, joint=JI["left_ankle"]),
        _Station(ankle + np.array([0.0, -0.012 * H, 0.0]), 0.018 * H * g, 0.021 * H * g),
    ]
    parts = [_tube(leg, [2, 4, 4, 2, 3, 4, 2, 2], 24, _Z, JI["pelvis"], (0.6, 0.6), blend=0.6)]
    # foot, along +z from heel to toes
    y0 = FLOOR_Y
    fj = J["left_foot"]
    ax, az = ankle[0], ankle[2]
    fz = lambda frac: az + frac * H * foot  # noqa: E731
    fx = lambda frac: ax + (fj[0] - ax) * frac / 0.075  # noqa: E731
    foot_st = [
        _Station(np.array([fx(-0.018), y0 + 0.026 * H, fz(-0.018)]), 0.022 * H * g, 0.026 * H),
        _Station(np.array([fx(0.0), y0 + 0.034 * H, fz(0.0)]), 0.025 * H * g, 0.034 * H),
        _Station(np.array([fx(0.040), y0 + 0.025 * H, fz(0.040)]), 0.029 * H * g, 0.025 * H),
        _Station(fj, 0.031 * H * g, 0.015 * H, joint=JI["left_foot"]),
        _Station(np.array([fx(0.108), y0 + 0.011 * H, fz(0.108)]), 0.027 * H * g, 0.011 * H),
    ]
    # u = x (width), w = d x u = z x x = y (height)
    ft = _tube(foot_st, [3, 3, 3, 3], 20, _X, JI["left_ankle"], (0.5, 0.9), blend=0.5)
    toe_z, heel_z = fz(0.108) + 0.9 * 0.011 * H, fz(-0.018) - 0.5 * 0.022 * H
    v = ft.vertices
    ft.points["left_big_toe"] = int(np.argmin(np.linalg.norm(v - [fx(0.108) - 0.012 * H, y0 + 0.008 * H, toe_z - 0.004 * H], axis=1)))
    ft.points["left_small_toe"] = int(np.argmin(np.linalg.norm(v - [fx(0.108) + 0.022 * H, y0 + 0.008 * H, toe_z - 0.020 * H], axis=1)))
    ft.points["left_heel"] = int(np.argmin(np.linalg.norm(v - [fx(-0.018), y0 + 0.004 * H, heel_z], axis=1)))
    parts.append(ft)
    # arm: collar -> shoulder -> elbow -> wrist -> hand -> finger tips, u = y (up), w = d x u
    col, sho, elb, wri, hand = (J[k] for k in ("left_collar", "left_shoulder", "left_elbow", "left_wrist", "left_hand"))
    arm_dir = (hand - wri) / np.linalg.norm(hand - wri)
    hl = 0.108 * H * p["arm_length"]  # hand length
    arm = [
        _Station(col + np.array([-0.02 * H, -0.004 * H, 0.0]), 0.032 * H * g, 0.036 * H * g),
        _Station(col, 0.034 * H * g, 0.038 * H * g, joint=JI["left_collar"]),
        _Station(sho, 0.034 * H * g, 0.032 * H * g, joint=JI["left_shoulder"]),
        _Station(sho + 0.45 * (elb - sho), 0.027 * H * g, 0.028 * H * g),
        _Station(elb, 0.021 * H * g, 0.022 * H * g, joint=JI["left_elbow"]),
        _Station(elb + 0.25 * (wri - elb), 0.024 * H * g, 0.025 * H * g),
        _Station(wri, 0.012 * H * g, 0.018 * H * g, joint=JI["left_wrist"]),
        _Station(wri + 0.28 * hl * arm_dir, 0.014 * H * g, 0.025 * H * g),
        _Station(hand, 0.012 * H * g, 0.027 * H * g, joint=JI["left_hand"]),
        _Station(wri + 0.80 * hl * arm_dir, 0.008 * H * g, 0.024 * H * g),
    ]
    parts.append(_tube(arm, [2, 3, 5, 4, 2, 6, 2, 2, 3], 18, _Y, JI["spine3"], (0.6, 1.2), blend=0.7))
    # thumb: from the palm forward and out
    t0 = wri + 0.20 * hl * arm_dir + np.array([0.0, -0.002 * H, 0.016 * H])
    t1 = t0 + np.array([0.030 * H, -0.004 * H, 0.018 * H]) * p["arm_length"]
    thumb = [_Station(t0, 0.008 * H * g, 0.009 * H * g), _Station(t1, 0.006 * H * g, 0.007 * H * g)]
    parts.append(_tube(thumb, [4], 10, _Y, JI["left_wrist"], (0.8, 1.0)))
    # eyes and ears (left)
    hc = J["head"] + hs * np.array([0.0, 0.041 * H, 0.012 * H])
    eye_c = hc + hs * H * np.array([0.018, 0.0, 0.058 * np.sqrt(1 - (0.018 / 0.046) ** 2) - 0.004])
    eye = _ellipsoid(eye_c, hs * H * np.full(3, 0.0075), JI["head"], 5, 8, R=_Y_TO_Z)
    eye.points["left_eye"] = len(eye.vertices) - 1
    ear_c = hc + hs * H * np.array([0.045, -0.004, -0.004])
    ear = _ellipsoid(ear_c, hs * H * np.array([0.017, 0.006, 0.011]), JI["head"], 6, 10, R=_Y_TO_X)
    # local +y pole -> world +x: R @ (0,1,0) = (1,0,0); that is the last vertex
    ear.points["left_ear"] = len(ear.vertices) - 1
    return [_outward(pp) for pp in parts] + [_outward(eye), _outward(ear)]


def _mirror(part: _Part) -> _Part:
    perm = np.array([JOINT_INDEX[_mirror_name(n)] for n in JOINT_NAMES])
    return _Part(
        vertices=part.vertices * np.array([-1.0, 1.0, 1.0]),
        faces=part.faces[:, ::-1].copy(),
        weights=part.weights[:, perm],
        rings={int(perm[j]): ids for j, ids in part.rings.items()},
        points={_mirror_name(k): v for k, v in part.points.items()},
    )


@dataclass
class StandinMesh:
    """A generated body: one mesh with its rigging (numpy, float64)."""

    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) int
    weights: np.ndarray  # (V, 24)
    J_regressor: np.ndarray  # (24, V)
    landmarks: dict[str, int]
    component_sizes: list[int]


def build_mesh(factors: np.ndarray | None = None) -> StandinMesh:
    """Generate the stand-in mesh for factor values ``(10,)`` (mean body when None)."""
    f = mean_factors() if factors is None else np.asarray(factors, dtype=np.float64)
    left = _left_parts(f)
    parts = _centre_parts(f) + left + [_mirror(pp) for pp in left]
    verts, faces, weights, sizes = [], [], [], []
    J_reg = []
    rings: dict[int, np.ndarray] = {}
    landmarks: dict[str, int] = {}
    off = 0
    for pp in parts:
        verts.append(pp.vertices)
        faces.append(pp.faces + off)
        weights.append(pp.weights)
        sizes.append(len(pp.vertices))
        for j, ids in pp.rings.items():
            rings[j] = ids + off
        for k, i in pp.points.items():
            landmarks[k] = int(i + off)
        off += len(pp.vertices)
    V = off
    J_reg = np.zeros((NUM_JOINTS, V))
    for j in range(NUM_JOINTS):
        ids = rings[j]
        J_reg[j, ids] = 1.0 / len(ids)
    W = np.concatenate(weights, 0)
    W = W / W.sum(1, keepdims=True)
    return StandinMesh(np.concatenate(verts, 0), np.concatenate(faces, 0), W, J_reg,
                       {k: landmarks[k] for k in LANDMARK_NAMES}, sizes)


def factor_jacobian(step: float = 0.01) -> np.ndarray:
    """Derivatives of the generated vertices with respect to the factors' z-scores at the mean.

    ``-> D (V, 3, 10)``: ``D[..., k] = d vertices / d z_k`` with ``factor_k = mean_k + std_k z_k``,
    by central differences of ``step`` standard deviations.
    """
    f0 = mean_factors()
    dirs = []
    for k, (_, _, std) in enumerate(FACTORS):
        h = np.zeros(NUM_FACTORS)
        h[k] = step * std
        dirs.append((build_mesh(f0 + h).vertices - build_mesh(f0 - h).vertices) / (2.0 * step))
    return np.stack(dirs, -1)


def shape_pca(D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact PCA of the vertex offsets ``D z``, ``z ~ N(0, I)`` (the linearized body distribution).

    ``D (V, 3, F)`` -> ``shapedirs (V, 3, F)`` (component k = eigenvector of the offset covariance
    times the square root of its eigenvalue, decreasing), ``variances (F,)`` (the eigenvalues, m^2
    summed over vertices), ``component_factors (F, F)`` (row k: factor z-scores of one unit of
    component k; orthogonal, so ``z = component_factors.T @ betas``). Each row's largest-magnitude
    entry is positive.
    """
    V = D.shape[0]
    U, S, Wt = np.linalg.svd(D.reshape(3 * V, -1), full_matrices=False)
    sign = np.sign(Wt[np.arange(len(S)), np.argmax(np.abs(Wt), axis=1)])
    U, Wt = U * sign, Wt * sign[:, None]
    return (U * S).reshape(V, 3, -1), S ** 2, Wt


def generate_standin(step: float = 0.01) -> dict[str, np.ndarray]:
    """The stand-in model in SMPL ``.npz`` layout plus landmarks. Deterministic.

    Keys: ``v_template (V,3)`` (the mean-factor body), ``shapedirs (V,3,10)`` (the PCA
    components, module docstring), ``posedirs (V,3,207)`` (zeros), ``J_regressor (24,V)``,
    ``weights (V,24)``, ``f (F,3)``, ``kintree_table (2,24)``, ``landmarks (11,)`` vertex ids with
    ``landmark_names (11,)``, ``J_rest (24,3)`` the designed rest joints;
    ``factor_names``/``factor_mean``/``factor_std`` the body distribution and
    ``component_factors (10,10)`` (row k: factor z-scores moved by ``beta_k = 1``) documenting the
    shape space. ``step``: central-difference step in standard deviations.
    """
    f0 = mean_factors()
    mesh = build_mesh(f0)
    V = len(mesh.vertices)
    shapedirs, _, loadings = shape_pca(factor_jacobian(step))
    kintree = np.stack([np.array(PARENTS, dtype=np.int64), np.arange(NUM_JOINTS, dtype=np.int64)])
    return {
        "v_template": mesh.vertices.astype(np.float32),
        "shapedirs": shapedirs.astype(np.float32),
        "posedirs": np.zeros((V, 3, (NUM_JOINTS - 1) * 9), dtype=np.float32),
        "J_regressor": mesh.J_regressor.astype(np.float32),
        "weights": mesh.weights.astype(np.float32),
        "f": mesh.faces.astype(np.int32),
        "kintree_table": kintree,
        "landmarks": np.array([mesh.landmarks[n] for n in LANDMARK_NAMES], dtype=np.int64),
        "landmark_names": np.array(LANDMARK_NAMES),
        "J_rest": design_joints(f0).astype(np.float32),
        "factor_names": np.array([n for n, _, _ in FACTORS]),
        "factor_mean": np.array([m for _, m, _ in FACTORS], dtype=np.float32),
        "factor_std": np.array([s for _, _, s in FACTORS], dtype=np.float32),
        "component_factors": loadings.astype(np.float32),
    }


def write_standin(path, arrays: dict[str, np.ndarray] | None = None) -> None:
    """Write the stand-in (compressed ``.npz``)."""
    np.savez_compressed(path, **(generate_standin() if arrays is None else arrays))
