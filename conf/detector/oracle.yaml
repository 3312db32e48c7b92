# @package perception.detector
# Instance segmentation + an error model standing in for the paper's YOLOv3 boxes; the error model is
# OracleErrorModel's (pharmapick/perception/detectors.py), e.g. perception.detector.centre_px=3.
name: oracle
