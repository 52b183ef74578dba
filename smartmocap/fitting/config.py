"""The fitter's configuration: one typed tree, ``configs/fit/*.yaml`` set its keys.

A fit runs STAGES (``FitConfig.chunks``, ``.stitched``, ``.final``), each a list of PHASES run
by one generic runner (``fitting/stages.py``). A phase says which variable groups are free
(``free``: ``cameras``, ``focal``, ``root``, ``pose``, ``betas``), whether frame 0's root stays
fixed (``anchor_first_root``: the chunk's origin, the paper's phase (c)), the optimizer, its
iterations and learning rates, an early stop, and the energy weights (``fitting/energies.py``
``EnergyWeights``). The paper's three phases per optimization are (a) cameras, (b) cameras +
root, (c) everything but frame 0's root.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from smartmocap import config
from smartmocap.errors import InputError
from smartmocap.fitting.energies import DEFAULT_SIGMA_PX, EnergyWeights
from smartmocap.fitting.ground import GroundConfig
from smartmocap.fitting.resolve import ResolveConfig
from smartmocap.fitting.smoothing import SmoothConfig
from smartmocap.fitting.swaps import SwapConfig
from smartmocap.priors.energy import ENERGY_KINDS

GROUPS = ("cameras", "focal", "root", "pose", "betas", "pose_res")


@dataclass
class PhaseConfig:
    """One optimization phase."""

    name: str = "c"
    """Label in logs and summary.json."""
    free: list[str] = field(default_factory=lambda: ["cameras", "root", "pose", "betas"])
    """Variable groups optimized: cameras, focal, root (translation + orientation), pose (pose-VAE
    latent), betas, pose_res (a rotation of each joint after the decoded pose, ``problem.py``; the
    smooth stage's)."""
    anchor_first_root: bool = True
    """Keep frame 0's root translation and orientation fixed (the chunk's origin)."""
    optimizer: Literal["adam", "lbfgs"] = "adam"
    """``adam`` or ``lbfgs`` (strong-Wolfe line search)."""
    iters: int = 200
    """Most optimizer steps (L-BFGS: outer iterations of ``lbfgs_inner`` evaluations)."""
    lr_cameras: float = 0.01
    """Adam learning rate of camera parameters (authors: 0.01)."""
    lr_time: float = 0.01
    """Adam learning rate of the cameras' clock shifts (frames; ``init.sync`` auto, final stage)."""
    lr_body: float = 0.01
    """Adam learning rate of body parameters (authors: 0.001)."""
    lr_lbfgs: float = 1.0
    """L-BFGS step size."""
    lbfgs_inner: int = 20
    """L-BFGS function evaluations per outer iteration (``max_iter``)."""
    tol: float = 1e-5
    """Early stop when the total energy improved by less than this fraction over ``patience`` steps
    (0: run every iteration)."""
    patience: int = 20
    """Steps over which ``tol`` is measured."""
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    """Energy weights of this phase."""
    sigma_px: float | None = None
    """Geman-McClure scale (pixels) of this phase (None: the fit's ``sigma_px``): a wide kernel in
    the first phases and the fit's own later is graduated non-convexity."""


@dataclass
class StageConfig:
    """One optimization stage: its phases in order."""

    phases: list[PhaseConfig] = field(default_factory=list)
    """Phases run one after the other on the same variables."""


@dataclass
class MvgConfig:
    """Multi-view geometry of stage 1 (``fitting/mvg.py`` ``relative_cameras``): the static
    cameras' relative poses, the moving cameras' per-frame poses and the 3D keypoints from the 2D
    keypoints."""

    min_conf: float = 0.3
    """Detections with at least this confidence (and finite) are point correspondences."""
    scale: Literal["body", "baseline"] | None = None
    """Global scale of the reconstruction: ``body``, the median triangulated limb lengths equal
    nominal adult ones (roughly metric); ``baseline``, the initial pair's cameras are 1 apart (also
    the fallback when no limb can be measured). None: ``body`` when the keypoint format is known
    (the fitter's case), else ``baseline``."""
    ransac_px: float = 4.0
    """Inlier threshold (pixels) of the essential-matrix and PnP RANSAC."""
    gate_px: float = 15.0
    """Largest reprojection residual (pixels) of a view kept in a triangulation; a moving camera's
    frame counts as measured with ``min_frame_points`` residuals under it."""
    f_scale_px: float = 2.0
    """Soft-L1 scale (pixels) of the bundle adjustment and the moving-camera refinement (twice it:
    the Huber scale of the triangulation)."""
    min_pair_points: int = 30
    """Shared confident detections, and triangulated inliers, an initial camera pair needs."""
    min_frame_points: int = 6
    """Points a moving camera's frame needs to be measured by PnP (a static camera: 12 or this,
    whichever is more)."""
    ba_max_points: int = 1500
    """Most points in the bundle adjustment (drawn at random beyond it), so its cost is bounded."""
    ba_max_nfev: int = 60
    """Most residual evaluations of the bundle adjustment."""
    smooth_rot: float = 0.5
    """Weight of the second differences of a moving camera's rotation in its refinement (pixels of
    image shift, focal x angle); 0 with ``smooth_pos`` 0: the per-frame PnP poses are kept."""
    smooth_pos: float = 5.0
    """Weight of the second differences of a moving camera's centre (pixels of shift of a point at
    the median depth)."""
    track_max_iters: int = 30
    """Most Levenberg-Marquardt steps of a moving camera's refinement."""
    init_pairs: int = 3
    """How many of the best-scoring initial camera pairs are each grown into a full static
    solution; the one that places the most cameras with the lowest median reprojection residual
    is kept (a wrong essential matrix can score well on its own pair and still leave every other
    camera with a poor fit)."""


@dataclass
class InitConfig:
    """Stage 1, initialization."""

    method: Literal["auto", "regressor", "mvg"] = "auto"
    """``regressor``: per-view regressor (or PARE) estimates; ``mvg``: multi-view geometry on the
    keypoints for the static cameras' relative poses, with the regressor's up direction and
    scale; ``auto``: mvg when two or more static cameras see the subject, else regressor."""
    weights: str | None = None
    """Keypoint-regressor weights (None: the shipped ones)."""
    use_pare: bool = True
    """Use PARE outputs from regressor/<camera>/ where present."""
    mvg_trust_static: int = 3
    """With this many static cameras or more, multi-view geometry is used without the views check
    (``method`` auto): an over-determined reconstruction is checked by its own residuals, while
    the regressor's body orientations on real detections can be 30-40 deg off. With fewer (two
    static cameras, where a wrong reconstruction can still reproject well) the views must agree."""
    mvg_min_spread_m: float = 0.0
    """``method`` auto: use the multi-view geometry only when the subject's triangulated points
    spread at least this much (metres, standard deviation along their second principal axis,
    ``mvg.structure_spread``; written to summary.json as ``mvg_structure_std_m``), else the
    regressor places the cameras. 0: off (the default). A person moving in place is a thin
    vertical stick for the geometry: measured on synthetic scenes with real-detector noise, 0.11-0.15
    m gave relative rotations 4-22 deg off, 0.51 m and more 0.1-2.7 deg; the real Pose2Sim capture
    (correct geometry) had 0.30 m. Too few scenes to choose a default (docs/DECISIONS.md)."""
    mvg_hold: Literal["none", "rotations", "poses"] = "none"
    """When the static cameras come from multi-view geometry (``method`` mvg, or auto where it
    agrees with the views): hold their ``rotations`` or whole ``poses`` fixed in the stages
    named in ``mvg_hold_stages`` (a 25-frame chunk sees less than the whole sequence that placed
    them, and the priors pull the joint optimum away from the geometric one). ``none``: free."""
    mvg_hold_stages: list[str] = field(default_factory=lambda: ["chunks", "stitched", "final"])
    """The stages (``chunks``, ``stitched``, ``final``) in which ``mvg_hold`` applies."""
    mvg: MvgConfig = field(default_factory=MvgConfig)
    """The multi-view geometry's own options."""
    sync: Literal["auto", "none", "given"] = "auto"
    """The cameras' clocks (``fitting/sync.py``). ``given``: camera ``c``'s frame ``f`` is at
    ``time_offset_s + f / fps`` of its cameras.yaml entry (no offset: 0; no fps: the sequence's);
    ``auto``: the offsets cameras.yaml does not give are estimated from the keypoints (within
    ``sync_range_s``) and refined in the fit (``sync_refine``); ``none``: frames matched by the
    numbers in the file names, cameras.yaml's offsets ignored (one frame rate for every camera).
    Synchronized captures come out of ``auto`` with offsets of 0 (an estimate within 1/15 s of 0,
    two frames at 30 fps, is taken as 0 and not refined)."""
    sync_range_s: float = 3.0
    """``sync: auto``: the offsets searched, +- this many seconds against the first camera."""
    sync_refine: bool = True
    """``sync: auto``: refine the estimated offsets to a fraction of a frame against the stitched
    body before the final stage (each camera's detections against the body at its own times)."""


@dataclass
class FitConfig:
    """Everything ``smartmocap fit`` needs."""

    sequence: str = ""
    """The sequence folder."""
    out: str = ""
    """Output folder (result.npz, config.yaml, stages/, summary.json)."""
    cameras: list[str] | None = None
    """Camera subset by name (None: all cameras of cameras.yaml)."""
    frames: str | None = None
    """Frame range ``A:B`` of the sequence's frame axis (None: all)."""
    output_rows: Literal["input", "prior"] = "input"
    """Rows of result.npz: ``input``, one per input frame (``frame_ids`` = the input's frame
    numbers, ``fps`` = the input's); ``prior``, the motion prior's 30 fps grid from the first
    frame (``fps`` 30, ``frame_ids`` = grid index, ``input_frame`` = each row's fractional
    position on the input frame axis; poses interpolated). The same at 30 fps input."""
    device: str = "cpu"
    """``cpu``, ``cuda`` or ``cuda:N``."""
    seed: int = 0
    """Seed of every random choice (the fit is deterministic for a given seed)."""
    body_model: str = "standin"
    """Body model (``standin`` or a SMPL file)."""
    motion_prior: str | None = None
    """Motion-prior weights (None: the shipped ones)."""
    pose_prior: str | None = None
    """Pose-prior weights (None: the shipped ones)."""
    motion_energy: str = "rec_pos"
    """Kind of the motion-prior energy (``priors/energy.py`` ``ENERGY_KINDS``; the paper's is ``mu2``)."""
    motion_stride: int = 5
    """Stride between the motion prior's 25-frame windows in the stitched and final stages."""
    known_cameras: bool = False
    """Take the cameras from cameras.yaml extrinsics and keep them fixed (the calibrated oracle)."""
    people: int | Literal["auto"] = 1
    """How many people to fit (``fitting/people.py``): ``1``, the subject each camera tracks, as
    before; ``N``, the N people seen most, every camera's tracks associated across the views; or
    ``auto``, every person seen by two or more cameras for at least ``min_person_s``."""
    min_person_s: float = 1.0
    """With ``people: auto``: the least time (seconds) a person must be seen by two or more cameras."""
    refine_focal: bool | None = None
    """Refine the cameras' focal lengths (fx and fy scaled together; principal point fixed) in every
    phase that optimizes the cameras: ``true`` every camera's, ``false`` none, None (the default)
    those of the cameras whose cameras.yaml gives no ``K`` (``K: auto``: a focal guessed from the
    image size)."""
    init: InitConfig = field(default_factory=InitConfig)
    """Stage 1."""
    chunk_length: int = 25
    """Frames per chunk of stage 2 (the motion prior's window)."""
    chunk_overlap: int = 10
    """Frames shared by neighbouring chunks (authors: 10)."""
    stitch_len: int = 2
    """Chunks stitched at a time in each stitching round (-1: all at once)."""
    robust: Literal["l2", "gm"] = "gm"
    """Reprojection loss: ``l2`` or Geman-McClure."""
    sigma_px: float = DEFAULT_SIGMA_PX
    """Geman-McClure scale, pixels."""
    agreement: float = 0.0
    """> 0: each point's Geman-McClure scale is at least this times the median residual of the
    views that see it (three or more; ``energies.agreement_scale``): consistent evidence pulls
    the body, one view's gross error does not. 0: ``sigma_px`` for every point."""
    views: Literal["sum", "mean"] = "sum"
    """E_2D and the camera smoothness terms over the cameras: ``sum`` of each camera's mean (more
    views weigh more against the priors; the paper, eq. 4) or their ``mean``."""
    ground: GroundConfig = field(default_factory=GroundConfig)
    """Foot contacts, the ground plane and the world's levelling (``fitting/ground.py``)."""
    swaps: SwapConfig = field(default_factory=SwapConfig)
    """Left/right swaps of the detections found against the body and undone before the final
    stage (``fitting/swaps.py``)."""
    resolve: ResolveConfig = field(default_factory=ResolveConfig)
    """Every camera re-solved against the stitched body before the final stage
    (``fitting/resolve.py``)."""
    smoothing: SmoothConfig = field(default_factory=SmoothConfig)
    """How the joints are smoothed for the ``smooth`` phases (``fitting/smoothing.py``)."""
    keypoint_weights: dict[str, float] = field(default_factory=dict)
    """Per-keypoint weights of the reprojection term by name (e.g. ``{left_hip: 0.5}``; others 1)."""
    chunks: StageConfig = field(default_factory=StageConfig)
    """Stage 2: every chunk, batched."""
    stitched: StageConfig = field(default_factory=StageConfig)
    """Stage 3: after each stitching round."""
    final: StageConfig = field(default_factory=StageConfig)
    """Stage 4: the whole sequence."""
    smooth: StageConfig = field(default_factory=StageConfig)
    """The final stage's last step: the body fitted to its own joints smoothed
    (``fitting/smoothing.py``, the ``joint_target`` energy); no phases (or ``smoothing.enabled``
    false): the final stage's motion as it is."""
    overwrite: bool = False
    """Replace an existing result in ``out``."""
    resume: bool = False
    """Continue from the last completed stage in ``out/stages``."""
    progress: bool = True
    """Show progress bars."""

    validate_on_load = True  # not a field: smartmocap.config.load calls validate(file) on every FitConfig it loads

    def validate(self, source=None) -> None:
        """InputError naming the first impossible value (every check of a config value is here,
        run as the config loads and again by ``fit``; what needs the sequence, its cameras and
        keypoint names, is checked as it is read)."""
        def bad(msg: str) -> None:
            raise InputError(source, msg)

        if self.chunk_length < 2:
            bad(f"chunk_length must be >= 2, got {self.chunk_length}")
        if not 0 <= self.chunk_overlap < self.chunk_length:
            bad(f"chunk_overlap must be in [0, chunk_length), got {self.chunk_overlap}")
        if self.stitch_len == 0 or self.stitch_len < -1:
            bad(f"stitch_len must be >= 1 or -1 (all), got {self.stitch_len}")
        if self.motion_stride < 1:
            bad(f"motion_stride must be >= 1, got {self.motion_stride}")
        if self.sigma_px <= 0:
            bad(f"sigma_px must be positive, got {self.sigma_px}")
        if not (math.isfinite(self.agreement) and self.agreement >= 0):
            bad(f"agreement must be >= 0 (0: off), got {self.agreement}")
        try:
            self.smoothing.validate()
            self.swaps.validate()
            self.resolve.validate()
        except ValueError as e:
            bad(str(e))
        if not (math.isfinite(self.init.sync_range_s) and self.init.sync_range_s > 0):
            bad(f"init.sync_range_s must be positive (seconds), got {self.init.sync_range_s}")
        if self.motion_energy not in ENERGY_KINDS:
            bad(f"motion_energy must be one of {', '.join(ENERGY_KINDS)}, got {self.motion_energy!r}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            bad(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        for sname in ("chunks", "stitched", "final", "smooth"):
            for p in getattr(self, sname).phases:
                unknown = [g for g in p.free if g not in GROUPS]
                if unknown:
                    bad(f"{sname} phase {p.name!r}: unknown variable group(s) {unknown}; known: {', '.join(GROUPS)}")
                if p.iters < 0:
                    bad(f"{sname} phase {p.name!r}: iters must be >= 0")
                if p.optimizer not in ("adam", "lbfgs"):
                    bad(f"{sname} phase {p.name!r}: optimizer must be adam or lbfgs, got {p.optimizer!r}")
                if p.sigma_px is not None and not p.sigma_px > 0:
                    bad(f"{sname} phase {p.name!r}: sigma_px must be positive, got {p.sigma_px}")
                if p.optimizer == "lbfgs" and not p.lr_lbfgs >= 0:
                    bad(f"{sname} phase {p.name!r}: lr_lbfgs must be >= 0, got {p.lr_lbfgs}")
        bad_stages = [st for st in self.init.mvg_hold_stages if st not in ("chunks", "stitched", "final")]
        if bad_stages:
            bad(f"init.mvg_hold_stages: unknown stage(s) {bad_stages}; known: chunks, stitched, final")
        if not (math.isfinite(self.init.mvg_min_spread_m) and self.init.mvg_min_spread_m >= 0):
            bad(f"init.mvg_min_spread_m must be >= 0 (metres; 0: off), got {self.init.mvg_min_spread_m}")
        if self.frames is not None:
            parse_frames(self.frames, source)
        if not (self.people == "auto" or (isinstance(self.people, int) and self.people >= 1)):
            bad(f"people must be a count >= 1 or 'auto', got {self.people!r}")
        if not (math.isfinite(self.min_person_s) and self.min_person_s >= 0):
            bad(f"min_person_s must be >= 0 (seconds), got {self.min_person_s}")


def parse_frames(text: str, source=None) -> slice:
    """``"A:B"`` (either side may be empty) -> ``slice(A, B)``; InputError otherwise."""
    try:
        a, b = text.split(":")
        return slice(int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise InputError(source, f"frames must look like A:B (e.g. 0:300), got {text!r}") from None


DEFAULT_CONFIG_FILE = Path(__file__).resolve().parent / "default.yaml"
"""The default schedule (``configs/fit/default.yaml`` links to it)."""


def default_fit_config(sequence: str = "", out: str = "", **overrides) -> FitConfig:
    """The default schedule with ``sequence``, ``out`` and any other field overridden (validated)."""
    return config.load(FitConfig, DEFAULT_CONFIG_FILE, overrides={"sequence": sequence, "out": out, **overrides})
