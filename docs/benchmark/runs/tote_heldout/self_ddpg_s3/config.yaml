seed: 3
algo:
  name: self_ddpg
  variant: ''
  network:
    conv_channels:
    - 8
    - 16
    - 32
    input_pool: 1
    feature_dim: 256
    actor_hidden:
    - 128
    actor_layer_norm: true
    critic_feature_dim: 256
    critic_action_dim: 256
    critic_merge_dim: 128
    shared_encoder: true
    observation_key: observation
  optim:
    lr_actor: 0.001
    lr_critic: 0.001
    betas:
    - 0.9
    - 0.999
    eps: 1.0e-08
    weight_decay: 0.0
    grad_clip: null
  noise:
    kind: null
    sigma: 0.2
    sigma_end: 0.2
    annealing_steps: 10000
    ou_theta: 0.15
    param_sigma_init: 0.1
    param_target_std: 0.2
    param_alpha: 1.01
    param_sigma_min: 0.001
    param_sigma_max: 1.0
    param_resample_every: null
    param_adapt_every: 1
    seed: null
  gamma: 0.99
  tau: 0.005
  loss_function: l2
  eval_networks: null
  refine_samples: 0
  refine_sigma: 0.1
  actor_encoder_grad: false
env:
  camera_width: 256
  camera_height: 256
  camera_above_table: 1.05
  camera_fovy: 35.0
  segmentation: auto
  physics_timestep: 0.004
  table_rgba:
  - 0.3
  - 0.32
  - 0.35
  - 1.0
  table_full_size:
  - 0.8
  - 0.8
  - 0.05
  table_offset:
  - 0.0
  - 0.0
  - 0.8
  randomization:
    name: standard
    calibration: estimate
    calibration_fixture_mm: 0.5
    calibration_error_mm: 0.0
    calibration_error_deg: 0.0
    camera_mount_mm: 10.0
    camera_mount_deg: 2.0
    camera_fovy_deg: 2.0
    light_dir_rad: 0.35
    extra_lights:
    - 0
    - 2
    table_shade:
    - -0.08
    - 0.08
    table_tint: 0.04
    light_scale:
    - 0.75
    - 1.25
    ambient_scale:
    - 0.8
    - 1.2
    color_temp_k:
    - 4000.0
    - 7500.0
    camera_vibration_mm: 0.5
    camera_vibration_deg: 0.05
    exposure:
    - 0.85
    - 1.15
    white_balance: 0.05
    rgb_noise: 2.0
    depth_noise: 0.002
    depth_correlated_m: 0.0005
    depth_scale_std: 0.001
    depth_quantum_m: 0.001
    depth_edge_dropout: 0.3
    depth_dark_dropout: 0.3
    depth_holes:
    - 0
    - 2
    pack_size_mm: 1.0
    pack_mass: 0.05
    pack_friction: 0.2
    label_variants:
    - 0
    - 7
    seal:
    - 0.9
    - 1.0
  faults:
    name: none
    vacuum_lost: 0.0
    vacuum_leak_share: 0.5
    frame_dropped: 0.0
    frame_frozen: 0.0
    depth_dropout: 0.0
    frame_burst:
    - 1
    - 3
    depth_dropout_share:
    - 0.3
    - 0.7
    camera_knocked: 0.0
    camera_knock_deg:
    - 0.5
    - 2.0
    load_cell_drift: 0.0
    load_cell_drift_g:
    - 5.0
    - 40.0
    robot_stopped: 0.0
  codes: auto
  scene:
    name: tote
    n_boxes: 24
    drugs: null
    distinct: false
    identical: false
    layout: tote
    x_range:
    - 0.0
    - 0.0
    y_range:
    - 0.0
    - 0.0
    yaw_range:
    - -3.141592653589793
    - 3.141592653589793
    min_gap: 0.01
    stack_fraction: 0.25
    tote_size:
    - 0.6
    - 0.4
    max_layers: 3
    skus_per_tote: 8
    target: random
    contact_radius: 0.06
    motions_per_request: 3
    move_aside: true
    order_size: 12
    rest_speed: 0.0005
  criteria:
    min_lift: 0.05
    max_tilt_deg: 20.0
    min_force: 1.0
    lift_height: 0.1
    suction_gain: 10.0
    bellows_deg: 25.0
    interlock: true
    load_cell_noise_g: 1.0
    mass_tolerance_g: 4.0
    scan_max_tilt_deg: 30.0
  catalogue: null
catalogue:
  source: generated
  n_skus: 2000
  seed: 0
  split: train
  heldout_fraction: 0.2
  today: '2026-12-18'
  expired_fraction: 0.05
robot:
  name: gantry
perception:
  depth_range_m: 0.01
  depth_offset_m: 0.01
  footprint_scale: 0.5
  size_range: 0.5
  angle_range: 1.5707963267948966
  snap_to_face: false
  face_margin_m: 0.008
  detector:
    centre_px: 1.5
    scale: 0.05
    angle_deg: 2.0
    miss_prob: 0.02
    name: learned
    weights: null
    runtime: auto
  spacing_px: 10
  crop_size: 64
  crop_pool: 2
  box_channels: true
  max_candidates: 32
  selection: random
  identify_by_appearance: true
trainer:
  total_attempts: 4000
  attempts_per_batch: 16
  warmup_attempts: 160
  updates_per_batch: 4
  batch_size: 64
  eval_every: 512
  eval_episodes: 48
  eval_seed: 1000000
  eval_workers: 0
  checkpoint_every: 0
  threads: 1
  device: auto
  progress: false
collector:
  workers: 1
  backend: mp
  ray_address: null
  ray_timeout_s: 30.0
  ray_cpus_per_worker: 1.0
  overlap: true
buffer:
  capacity: 20000
  memmap: false
  save_with_checkpoint: true
logger:
  backend: csv
  project: pharmapick
  wandb_mode: offline
recording:
  mode: every_n
  every: 100
  image_format: jpeg
checkpoint:
  keep: 3
benchmark:
  tier: tote_heldout
  fresh_episodes: 504
  fresh_seed: 7400000
  fresh_split: heldout
  fresh_randomization: shifted
  threshold: 0.5
resume: null
