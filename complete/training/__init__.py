"""Training the ScanComplete network on ``sc-datagen`` data, numpy and torch only (no Open3D, no pyrender).

* :mod:`.recipes`: named recipes (``cpu``): every setting of every level that a set of weights was
  trained with, so that ``sc-train --recipe NAME`` reproduces them;
* :mod:`.config`: :class:`~.config.TrainConfig`, the settings of one level's run;
* :mod:`.loss`: the loss of one level (TDF L1 or bins' cross entropy, plus weighted semantics);
* :mod:`.loop`: one level's run (data, model, optimisation, validation, checkpoints) and a recipe's
  levels in order;
* :mod:`.calibrate`: the label decision rule, fitted on a validation split.
"""
