# @package perception.detector
# A small fully convolutional network trained from scratch on the simulator's renders
# (pharmapick/perception/detector/model.py): no simulator state. weights: null is the shipped default
# (pharmapick/perception/detector/weights/learned_detector.pt); train others with
# python -m pharmapick.perception.detector.train, e.g. perception.detector.weights=PATH.pt
name: learned
