"""ROS 2 parameters files read the way rcl reads them: node keys, wildcards, namespaces.

Pure Python (PyYAML, no rclpy): :mod:`haptic_settle.cli.bringup` reads its ``--config``
with it, and :mod:`haptic_settle.nodes.runtime` uses it to check, before ``rclpy.init``,
that every ``--params-file`` exists and, once a node is up, that a file gave it any of its
parameters.

The rules are those of Jazzy's ``rcl_yaml_param_parser`` and rclpy (``node.cpp``,
``_populate_node_parameters_from_rcl_params``):

- A section is a node key whose mapping holds ``ros__parameters``; nested mappings above it
  are namespaces, joined with ``/`` (``left: {virtual_wall: {ros__parameters: ...}}`` is
  the key ``left/virtual_wall``).  Nested parameter mappings are joined with ``.``.
- A key without a leading ``/`` gets one.  ``/*`` matches one name token (a ``/`` and
  letters, digits, underscores),
  ``/**`` any number of them (none included), and the key must match the node's whole
  fully qualified name: ``/**/virtual_wall`` matches ``/virtual_wall`` and
  ``/left/virtual_wall``, ``/**`` matches every node, a bare ``virtual_wall`` only the root
  namespace's.
- The sections that match are applied in file order (a later value wins), files in
  command-line order.
"""

from pathlib import Path
import re

import yaml

PARAMETERS_KEY = 'ros__parameters'
_TOKEN = r'(/\w+)'


def node_key_matches(key: str, fqn: str) -> bool:
    """Return whether the node key ``key`` of a parameters file applies to node ``fqn``.

    Parameters
    ----------
    key : str
        A section's node key, e.g. ``'/**/virtual_wall'``, ``'left/virtual_wall'``, ``'/**'``.
    fqn : str
        The node's fully qualified name, e.g. ``'/left/virtual_wall'``.
    """
    if not key.startswith('/'):
        key = '/' + key
    # rcl's translation: each "/*" becomes one token, so "/**" becomes "(token)*"; the rest
    # of the key is taken as a regular expression, as rcl does (a node name has no other
    # special characters).
    try:
        return re.fullmatch(key.replace('/*', _TOKEN), fqn, re.ASCII) is not None
    except re.error:
        return False


def _flat_parameters(values: dict, prefix: str = '') -> dict:
    flat = {}
    for name, value in values.items():
        if isinstance(value, dict):
            flat.update(_flat_parameters(value, f'{prefix}{name}.'))
        else:
            flat[f'{prefix}{name}'] = value
    return flat


def sections(document, where: str = 'parameters file') -> list[tuple[str, dict]]:
    """Return the ``(node key, {parameter: value})`` sections of a parsed file, in order.

    Raises
    ------
    ValueError
        If the document is not a mapping of node keys, or a ``ros__parameters`` entry is
        not a mapping (the message names ``where`` and the key).
    """
    if document is None:
        return []
    if not isinstance(document, dict):
        raise ValueError(f'{where}: expected a mapping of node names')
    found = []

    def walk(mapping, namespace):
        for key, value in mapping.items():
            name = f'{namespace}/{key}' if namespace else str(key)
            if key == PARAMETERS_KEY:
                if not isinstance(value, dict):
                    raise ValueError(f'{where}: {namespace!r} needs a {PARAMETERS_KEY} mapping')
                found.append((namespace, _flat_parameters(value)))
            elif isinstance(value, dict):
                walk(value, name)
            else:
                raise ValueError(f'{where}: {name!r} is neither a namespace nor a node '
                                 f'with {PARAMETERS_KEY}')
    walk(document, '')
    return found


def read_sections(path) -> list[tuple[str, dict]]:
    """Read a parameters file; return its sections (:func:`sections`).

    Raises
    ------
    ValueError
        If the file cannot be read, is not YAML or not a parameters file (one line).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ValueError(f'parameters file {str(path)!r}: {error.strerror or error}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        where = getattr(error, 'problem_mark', None)
        line = f' (line {where.line + 1})' if where is not None else ''
        raise ValueError(f'parameters file {str(path)!r}: not valid YAML{line}') from None
    return sections(document, str(path))


def parameters_for(found: list[tuple[str, dict]], fqn: str) -> dict:
    """Return the parameters of node ``fqn`` from ``sections`` (matching ones merged in order)."""
    merged = {}
    for key, values in found:
        if node_key_matches(key, fqn):
            merged.update(values)
    return merged


def params_files(args) -> list[str]:
    """Return the ``--params-file`` paths of a command line's ``--ros-args`` parts, in order."""
    files, in_ros_args, args = [], False, list(args or ())
    for index, arg in enumerate(args):
        if arg == '--ros-args':
            in_ros_args = True
        elif arg == '--':
            in_ros_args = False
        elif in_ros_args and arg == '--params-file' and index + 1 < len(args):
            files.append(args[index + 1])
    return files


def unmatched_warning(path, found: list[tuple[str, dict]], fqn: str, declared) -> str | None:
    """Return the warning for a file that sets none of ``declared`` for ``fqn``, or None.

    Parameters
    ----------
    path : str
        The file (named in the warning).
    found : list of tuple
        Its sections (:func:`sections`).
    fqn : str
        The node's fully qualified name.
    declared : collection of str
        The parameters the node declared.
    """
    if set(parameters_for(found, fqn)) & set(declared):
        return None
    keys = ', '.join(key for key, _ in found) or 'none'
    return (f'parameters file {path} sets no parameter of {fqn} (its sections: {keys}): '
            f'running on defaults (a section /**/{fqn.rsplit("/", 1)[-1]} applies in '
            f'every namespace)')
