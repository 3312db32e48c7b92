# @package perception.detector
# A small fully convolutional network trained from scratch on the simulator's renders (perception/learned.py):
# no simulator state. weights: null is the shipped default (pharmapick/perception/weights/learned_detector.pt);
# train others with python -m pharmapick.perception.train_detector, e.g. perception.detector.weights=PATH.pt
name: learned
