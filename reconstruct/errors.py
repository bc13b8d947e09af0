"""The toolkit's error hierarchy.

Library code raises these and logs; only the CLI turns them into messages and
exit codes (2 for :class:`InputError`).
"""


class ScanCompleteError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class InputError(ScanCompleteError):
    """The user's input is malformed: says what was expected, what arrived and where."""


class DependencyError(ScanCompleteError):
    """An optional system library or package is missing; names what to install."""


class CheckpointError(ScanCompleteError):
    """A model checkpoint is missing, of the wrong format version or the wrong config."""
