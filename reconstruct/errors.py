"""The toolkit's error hierarchy.

Library code raises these and logs; only the CLI turns them into messages and
exit codes (2 for :class:`InputError`).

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


class ScanCompleteError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class InputError(ScanCompleteError):
    """The user's input is malformed: says what was expected, what arrived and where."""


class DependencyError(ScanCompleteError):
    """An optional system library or package is missing; names what to install."""


class CheckpointError(ScanCompleteError):
    """A model checkpoint is missing, of the wrong format version or the wrong config."""


def run_command(prog: str, parser, run, argv=None, interrupted: str = "interrupted") -> int:
    """A console script's ``main``: parse ``argv``, set up logging (``-v``), call ``run(args)``,
    and turn the toolkit's errors into one line on stderr and an exit code: 2 for bad input, 3 for
    a missing dependency, 1 for any other toolkit error, 130 when interrupted."""
    import logging
    import sys

    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(getattr(args, "verbose", 0), 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return run(args)
    except InputError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except DependencyError as err:
        print(f"{prog}: missing dependency: {err}", file=sys.stderr)
        return 3
    except ScanCompleteError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return 130
