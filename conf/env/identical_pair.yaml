# Two identical boxes: either one counts as the requested drug.
scene:
  name: identical_pair
  n_boxes: 2
  drugs: null
  distinct: false
  identical: true
  layout: scatter
  x_range: [-0.12, 0.12]
  y_range: [-0.12, 0.12]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  target: random
