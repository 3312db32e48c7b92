# A walled 600 x 400 mm tote (AutoStore class) with 24 packs of 8 SKUs, touching and stacked up to three deep;
# several packs of each SKU come from different lots. With catalogue=generated each pack carries its GS1 DataMatrix:
# the request is a SKU, the pack picked is the one of the earliest unexpired lot in view (FEFO).
#   python train.py catalogue=generated env=tote ; evaluation on unseen SKUs: catalogue.split=heldout
scene:
  name: tote
  n_boxes: 24
  drugs: null
  distinct: false
  identical: false
  layout: tote
  x_range: [0.0, 0.0]
  y_range: [0.0, 0.0]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  tote_size: [0.60, 0.40]
  max_layers: 3
  skus_per_tote: 8
  target: random
  order_size: 12  # requests per tote: the tote persists across them (a work order), dispensed packs leave
  motions_per_request: 3  # a request not served is tried again on what its attempt left, up to 3 attempts
  move_aside: true  # a request whose packs are all covered: the cell first moves a covering pack to a free spot
  contact_radius: 0.06  # physics near the cup only (bench physics --contact-radius: outcomes unchanged)
camera_above_table: 1.05
criteria:
  bellows_deg: 25.0  # the tote picker's bellows cup tilts up to 25 degrees to meet a leaning face (docs/stock.md section 2)
