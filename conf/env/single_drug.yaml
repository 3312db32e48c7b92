# One box at a random pose.
scene:
  name: single_drug
  n_boxes: 1
  drugs: null
  distinct: true
  identical: false
  layout: scatter
  x_range: [-0.12, 0.12]
  y_range: [-0.12, 0.12]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  target: random
