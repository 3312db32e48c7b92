# @package perception.detector
# Instance segmentation + an error model standing in for the paper's YOLOv3 boxes.
name: oracle
centre_px: 1.5
scale: 0.05
angle_deg: 2.0
miss_prob: 0.02
