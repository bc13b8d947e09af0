"""The toolkit's error hierarchy.

Library code raises these and logs; only the CLI turns them into messages and
exit codes (2 for :class:`InputError` and :class:`CheckpointError`).

Which error to raise:

* :class:`InputError` for every mistake that comes from outside the code: a file, a command-line
  argument, a configuration value or a combination of them (configuration dataclasses check their
  fields in ``__post_init__``), an argument that a caller passes to a public function, and asking
  a result for what its configuration did not make. Loaders validate what they read, and turn the
  ``ValueError`` of a type they build into an InputError that names the file.
* ``ValueError`` only for programming errors: an internal type built inconsistently (a
  :class:`~reconstruct.types.VoxelGrid` whose arrays disagree in shape, a mesh whose faces are not
  triangles), which no input can cause once the loaders have checked it.
"""
from __future__ import annotations


class ScanCompleteError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class InputError(ScanCompleteError):
    """The user's input is malformed: says what was expected, what arrived and where."""


class SettingError(InputError):
    """A setting out of its range, or two that conflict. The message names each setting by its
    configuration field (``stride``, ``mix_share``), as a Python caller knows it; a command names
    its option instead (:meth:`message`, which :func:`reconstruct.runtime.commands.error_report`
    calls with the command's options).

    ``template`` holds one ``{}`` per name in ``settings``, in order, e.g.
    ``SettingError(f"{{}} must be >= 1, got {stride}", "stride")``.
    """

    def __init__(self, template: str, *settings: str):
        self.template, self.settings = template, settings
        super().__init__(self.message({}))

    def message(self, names: dict[str, str]) -> str:
        """The message with each setting named as ``names`` says (a field missing there keeps its
        name); the last ``len(settings)`` ``{}`` are the settings' places, so a ``{}`` in a path
        before them stays as it is."""
        pieces = self.template.split("{}")
        cut = max(0, len(pieces) - 1 - len(self.settings))
        pieces = ["{}".join(pieces[: cut + 1])] + pieces[cut + 1:]
        named = [names.get(s, s) for s in self.settings][: len(pieces) - 1] + [""]
        return "".join(piece + name for piece, name in zip(pieces, named))


class DependencyError(ScanCompleteError):
    """An optional system library or package is missing; names what to install."""


class CheckpointError(ScanCompleteError):
    """A model checkpoint is missing, of the wrong format version or the wrong config."""


class Terminated(BaseException):
    """SIGTERM arrived: raised in the main thread, like ``KeyboardInterrupt`` for Ctrl-C, so that
    every ``finally`` runs (temporary files are removed) before the command exits with 143."""
