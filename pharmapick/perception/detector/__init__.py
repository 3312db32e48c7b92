"""The learned drug detector (``detector=learned``): everything about it in one place.

* :mod:`~pharmapick.perception.detector.model`: the network (``DrugSegNet``), decoding its output into one box
  per pack, ``LearnedDetector`` and loading/saving weights (the shipped ones: ``weights/``, each ``.pt``
  with its provenance ``.json`` beside it);
* :mod:`~pharmapick.perception.detector.data`: the exact labels of its training renders and their files (the
  renders: ``python -m pharmapick.detector_data OUT``, a command above the env stack);
* :mod:`~pharmapick.perception.detector.train`: training it (``python -m pharmapick.perception.detector.train DATA``);
* :mod:`~pharmapick.perception.detector.metrics`: its accuracy (detections matched to the true packs of a frame).

The interface every detector shares (:class:`~pharmapick.perception.detectors.Frame`,
:class:`~pharmapick.perception.detectors.Detection`) and the oracle and depth detectors stay in
:mod:`pharmapick.perception.detectors`. Nothing is imported here, so ``import pharmapick.perception.detector``
is free; import the module you need.
"""
