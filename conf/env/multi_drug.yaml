# Four distinct drugs, separated; one of them is requested each episode.
scene:
  name: multi_drug
  n_boxes: 4
  drugs: null
  distinct: true
  identical: false
  layout: scatter
  x_range: [-0.12, 0.12]
  y_range: [-0.12, 0.12]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  min_gap: 0.01
  target: random
