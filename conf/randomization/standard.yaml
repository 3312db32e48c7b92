# @package env.randomization
# What a real cell varies: the default for training. Per cell (fixed for one env seed): camera mounting error, field
# of view, light fixtures, table colour; per pick: light level and colour, camera vibration, exposure, white balance,
# sensor noise, and the packs. Perception is told the camera pose a ChArUco calibration of the cell estimates.
# Sources: robosuite DomainRandomizationWrapper defaults (camera +-1 cm and +-0.087 rad, fovy +-5 deg, light direction
# 0.35 rad, colours +-0.1, friction +-10%); Intel RealSense D415 at 0.5-1 m (depth RMS ~0.1-0.2% of range, 1 mm
# depth unit, invalid pixels at edges and on dark surfaces); Dex-Net 2.0 depth noise (multiplicative Gamma,
# correlated Gaussian-process noise); pack tolerances of the sensing issue (size +-1 mm, mass +-5%, friction +-20%).
name: standard
calibration: estimate
calibration_fixture_mm: 0.5    # a dowel-pin fixture
camera_mount_mm: 10.0          # robosuite: +-1 cm
camera_mount_deg: 2.0          # robosuite: +-5 deg; a bracket mounted by hand is within 2
camera_fovy_deg: 2.0           # lens tolerance (robosuite: +-5)
light_dir_rad: 0.35            # robosuite
extra_lights: [0, 2]
table_shade: [-0.08, 0.08]
table_tint: 0.04
light_scale: [0.75, 1.25]
ambient_scale: [0.8, 1.2]
color_temp_k: [4000.0, 7500.0] # warm-white LED to overcast daylight
camera_vibration_mm: 0.5
camera_vibration_deg: 0.05
exposure: [0.85, 1.15]
white_balance: 0.05
rgb_noise: 2.0                 # 8-bit levels
depth_noise: 0.002             # sigma = 0.002 z^2: 1.0 mm at 0.7 m (D415)
depth_correlated_m: 0.0005
depth_scale_std: 0.001         # Dex-Net's Gamma at shape 1e6 (its 1000 is for a 0.6 m Primesense stand-off)
depth_quantum_m: 0.001         # z16 at 1 mm units
depth_edge_dropout: 0.3
depth_dark_dropout: 0.3
depth_holes: [0, 2]
pack_size_mm: 1.0
pack_mass: 0.05
pack_friction: 0.2
label_variants: [0, 7]         # label art variants 0-7 (0: the catalogue's own); shifted holds out 8-15
seal: [0.9, 1.0]
