"""The cell's parts that :class:`~pharmapick.sim.task.PharmacyPick` composes, each owning its state and handed plain
state (the compiled model and data, the :class:`~pharmapick.sim.state.PickState`, the configs), never the task:
:mod:`~pharmapick.sim.cell.config` (the options), :mod:`~pharmapick.sim.cell.model` (the MJCF and ids),
:mod:`~pharmapick.sim.cell.seeds` (the random streams), :mod:`~pharmapick.sim.cell.placement` (an episode's set-up),
:mod:`~pharmapick.sim.cell.sensing` (the camera) and :mod:`~pharmapick.sim.cell.stock` (lots, serials and codes).
"""
