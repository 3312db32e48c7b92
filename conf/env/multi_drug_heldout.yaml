# Evaluation on drugs and poses not seen in training: four packs that are not in the training catalogue, on
# wider pose ranges (+-15 cm instead of +-12 cm). python -m pharmapick.evaluate checkpoint=... env=multi_drug_heldout
scene:
  name: multi_drug_heldout
  n_boxes: 4
  drugs: null
  distinct: true
  identical: false
  layout: scatter
  x_range: [-0.15, 0.15]
  y_range: [-0.15, 0.15]
  yaw_range: [-3.141592653589793, 3.141592653589793]
  min_gap: 0.01
  target: random
catalogue:
  - {name: losartan_50, size_mm: [85.0, 45.0, 22.0], mass_g: 35.0, color: [0.85, 0.9, 0.98], label_color: [0.6, 0.1, 0.5]}
  - {name: cetirizine_10, size_mm: [65.0, 35.0, 16.0], mass_g: 18.0, color: [0.25, 0.25, 0.6], label_color: [0.95, 0.6, 0.1]}
  - {name: levothyroxine_100, size_mm: [105.0, 55.0, 28.0], mass_g: 55.0, color: [0.95, 0.95, 0.85], label_color: [0.1, 0.55, 0.2]}
  - {name: prednisolone_5, size_mm: [125.0, 60.0, 36.0], mass_g: 120.0, color: [0.7, 0.2, 0.2], label_color: [0.9, 0.9, 0.9]}
