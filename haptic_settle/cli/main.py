"""The ``haptic-settle`` command line: one sub-command per feature.

Each module in :data:`COMMAND_MODULES` provides ``register(subparsers)``, which adds
its sub-commands with ``parser.set_defaults(func=handler)``; ``handler(args)`` returns
the process exit code.  Errors a user can cause (bad numbers, missing files) are
raised as :class:`ValueError` or :class:`OSError` and printed as one line.
"""

import argparse
import importlib
import sys

COMMAND_MODULES = (
    'haptic_settle.cli.theory',
    'haptic_settle.cli.plant',
    'haptic_settle.cli.analyze',
    'haptic_settle.cli.bringup',
    'haptic_settle.cli.demo',
    'haptic_settle.cli.host',
)


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with every sub-command registered.

    Returns
    -------
    argparse.ArgumentParser
        ``haptic-settle`` with every sub-command.
    """
    parser = argparse.ArgumentParser(
        prog='haptic-settle',
        description='Optimal settling time of a delayed haptic virtual wall (Hulin).',
    )
    subparsers = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv=None) -> int:
    """Run the command line; return the exit code.

    Parameters
    ----------
    argv : list of str, optional
        The arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status.
    """
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as error:
        print(f'haptic-settle {args.command}: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'haptic-settle {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
