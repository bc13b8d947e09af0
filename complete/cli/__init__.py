"""The command-line entry points, one module per command; nothing in the toolkit imports them.

========================  ==================================  ===========================================
command                   module                              does
========================  ==================================  ===========================================
``sc-reconstruct``        :mod:`complete.cli.reconstruct`     RGB-D frames in, (completed) mesh out
``sc-datagen``            :mod:`complete.cli.datagen`         procedural training data, or a preview
``sc-train``              :mod:`complete.cli.train`           train a recipe's levels (or one level)
``sc-calibrate``          :mod:`complete.cli.calibrate`       fit the label rule on a validation split
``sc-predict``            :mod:`complete.cli.predict`         a method's predictions over a split
``sc-eval``               :mod:`complete.cli.evaluate`        score a prediction folder
``sc-render``             :mod:`viz.cli`                      an offscreen image of a mesh
========================  ==================================  ===========================================

An option name means one thing in every command: ``--data DIR`` is a folder of splits (``train/``,
``val/``), ``--split-dir DIR`` one split that ``sc-datagen`` wrote, ``--out FILE`` an output file,
``--out-dir DIR`` an output folder, ``--weights DIR`` a folder of trained weights. Exit codes: 0
success, 2 bad input (one line on stderr), 3 a missing dependency, 130 interrupted, 143
terminated, 1 anything else (:func:`reconstruct.runtime.commands.run_command`).
"""
