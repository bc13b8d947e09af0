"""The ScanComplete network (Dai et al. 2018, Sec. 5), torch and numpy only (no Open3D, no pyrender).

* :mod:`.level`: one hierarchy level (:class:`~.level.LevelNet`, its :class:`~.level.LevelConfig`
  and the architecture presets), and how its outputs decode into a TDF and labels;
* :mod:`.groups`: the 8 interleaved voxel groups of stride 2 that a level predicts in turn;
* :mod:`.hierarchy`: :class:`~.hierarchy.ScanComplete`, the levels coarse to fine on whole scenes
  of any size, tiled when memory asks;
* :mod:`.numerics`: fp32, channels-last or bf16, chosen from the CPU's flags at run time;
* :mod:`.checkpoints`: weights and training checkpoints on disk;
* :mod:`.shipped`: the weights that ship in ``weights/cpu/``.
"""
