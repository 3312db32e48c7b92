# @package env.randomization
# Held-out ranges and assets, for evaluation only: label art variants training never saw (8-15), tables brighter than
# any trained on, and wider light, exposure, camera and depth-noise ranges than standard.yaml (whose sources apply).
# "Robust" means robust to what training never saw.
name: shifted
calibration: estimate
calibration_fixture_mm: 1.0
camera_mount_mm: 15.0
camera_mount_deg: 3.0
camera_fovy_deg: 3.0
light_dir_rad: 0.5
extra_lights: [0, 3]
table_shade: [0.08, 0.25]      # outside standard's [-0.08, 0.08]
table_tint: 0.08
light_scale: [0.55, 1.5]
ambient_scale: [0.6, 1.4]
color_temp_k: [3000.0, 9000.0]
camera_vibration_mm: 1.0
camera_vibration_deg: 0.1
exposure: [0.7, 1.3]
white_balance: 0.1
rgb_noise: 4.0
depth_noise: 0.004             # 2.0 mm at 0.7 m
depth_correlated_m: 0.001
depth_scale_std: 0.002
depth_quantum_m: 0.001
depth_edge_dropout: 0.6
depth_dark_dropout: 0.6
depth_holes: [0, 4]
pack_size_mm: 1.0
pack_mass: 0.05
pack_friction: 0.2
label_variants: [8, 15]
seal: [0.85, 1.0]
