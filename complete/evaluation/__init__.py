"""Evaluation of scene completion on ``sc-datagen`` splits (Dai et al. 2018, Sec. 6, Tables 1 to 3).

Two steps, so that every method is scored by one code path: ``sc-predict`` writes a method's
predictions for every shard of a split into a prediction folder (:mod:`.predictions`), and
``sc-eval`` scores such a folder against the shards' targets and the scenes' complete meshes
(:mod:`.scoring`) and writes the report (:mod:`.report`).

* :mod:`.metrics`: TDF L1 over the paper's regions, mesh accuracy, completeness and F-score;
* :mod:`.completed`: where a completion's completed surface lies against a reference scan, and
  how broken it is (its holes);
* :mod:`.methods`: the registry of methods that ``sc-predict --method`` runs (ours, the
  uncompleted input and the baselines);
* :mod:`.baselines`: screened Poisson reconstruction and 3D-EPN-style block-wise completion.

Imports neither the pipeline nor the command-line entry points.
"""
