"""Learning from real scans without ground truth: training pairs cut from RGB-D sequences
(:mod:`complete.selfsup.pairs`)."""
