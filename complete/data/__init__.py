"""ScanComplete's training and evaluation data, numpy and torch only (no Open3D, no pyrender).

* :mod:`.format`: the shard format (keys, dtypes, version) and the network's input encoding;
* :mod:`.splits`: a dataset folder (one split: its manifest and shards), read and checked;
* :mod:`.datasets`: torch datasets of whole scenes and crops for training and validation.

The data is made by :mod:`complete.synth` (``sc-datagen``).
"""
