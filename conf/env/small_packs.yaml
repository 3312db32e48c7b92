# The four smallest packs of the catalogue, separated; one is requested each episode. Eye drops (50 x 30 mm) lift only
# within +-5 mm of the top face's centre across the pack (+-15 along it): success is sparse for a policy that has
# not found the centre (../shared/diagnostics/offset_tolerance.py).
scene:
  name: small_packs
  n_boxes: 4
  drugs: [eye_drops_5ml, atorvastatin_10, vitamin_d3, omeprazole_20]
  distinct: true
  identical: false
  layout: scatter
  x_range: [-0.12, 0.12]
  y_range: [-0.12, 0.12]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  min_gap: 0.01
  target: random
