"""Infrastructure that every stage and command shares, not reconstruction itself.

* :mod:`.errors`: the toolkit's error hierarchy (input, dependency and checkpoint errors).
* :mod:`.commands`: :func:`~.commands.run_command`, the ``main`` of every console script: one line
  and an exit code per error, signals turned into exceptions so that cleanup runs.
* :mod:`.outputs`: files that appear whole or not at all, and the files of one run together.
* :mod:`.memory`: the memory this process may still use, read from the system.

It imports numpy at most: no Open3D, no torch.
"""
