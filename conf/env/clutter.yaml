# Nine boxes packed in touching rows, a quarter of them stacked on others; a visible one is requested.
scene:
  name: clutter
  n_boxes: 9
  drugs: null
  distinct: false
  identical: false
  layout: clutter
  x_range: [-0.13, 0.13]
  y_range: [-0.13, 0.13]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  stack_fraction: 0.25
  target: random
