# The shipped motion prior (smartmocap/assets/motion_prior_cpu.pt): a small CPU configuration of
# the paper's architecture and loss, trained on both Bandai-Namco datasets (import them with
# `python scripts/import_bandai.py --repo CLONE --out data/`, see README "Priors").
# Where it departs from the paper (configs/prior/paper.yaml) and why, measured with
# benchmarks/priors.py (figures in benchmarks/RESULTS.md):
# - D = L = 256 instead of 1024 (7.3 M parameters; weights stored as float16, 14.7 MB);
# - kl_max 0.1 (5 * MSE + w_kl * KL with KL averaged over latent dims). Measured after 10 epochs
#   on the same data: kl_max 1 (the paper's weight) reconstructs dataset-1 held-out motion to
#   10.3 cm and ranks corruptions no better; 0.1 gives 7.6 cm (5.8 cm with oversampling), 0.03
#   5.2 cm with oversampling and about the same ranking; the first shipped prior (0.001) was an
#   autoencoder whose ||mu||^2 did not rank implausible motion above real;
# - the 20-epoch cyclic annealing of the paper (ramp 10, hold 10) over epochs of 8 random windows
#   per clip (one window per clip and epoch, the paper's, gives ~45 steps per epoch here);
# - splits by file: dataset-2 takes 001-003 are a test split never trained on; the validation
#   split is dataset-1's earlier 34 held-out clips (val_pool), everything else trains;
# - oversample dataset-1 x6: its 138 training clips (dances, fights: harder motion) are 5 % of
#   the clips; without it their held-out reconstruction fell from 5.8 to 7.6 cm (kl_max 0.1);
# - AdamW lr 1e-3 with warmup and cosine decay, left-right mirroring, speed (time-warp)
#   augmentation 0.7-1.4x; ~40 min on 2 shared CPU cores (8,780 steps).
prior: motion
data: [data/bandai_processed, data/bandai2_processed]
val_pool: ["dataset-1_*"]
test_clips: ["dataset-2_*_00[123]"]
oversample: {"dataset-1_*": 6}
refloor: true
width: 256
latent: 256
window: 25
val_fraction: 0.2
split_seed: 0
windows_per_clip: 8
val_windows_per_clip: 16
mirror: true
speed_range: [0.7, 1.4]
epochs: 20
batch_size: 64
lr: 1.0e-3
min_lr: 2.0e-5
lr_schedule: cosine
warmup_steps: 200
weight_decay: 0.01
grad_clip: 1.0
rec_weight: 5.0
kl_max: 0.1
kl_cycle_epochs: 20
kl_ramp_epochs: 10
val_every: 5
device: cpu
num_threads: 2
num_workers: 0
export_dtype: float16
out: runs/motion_cpu
