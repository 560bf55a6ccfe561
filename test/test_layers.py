"""Imports point down the layers (haptic_settle/__init__.py): every module's, parsed with ast.

Every import counts, the ones inside functions too (a lazy import is still a dependency).
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / 'haptic_settle'
#: Sub-packages from the top down; the ones of one row import neither each other.
LAYERS = (('cli',), ('nodes',), ('experiment',), ('analysis',), ('plots',), ('loop', 'bag'),
          ('theory',), ('records',))
RANK = {name: rank for rank, row in enumerate(LAYERS) for name in row}
MODULES = sorted(PACKAGE.rglob('*.py'))


def imported(path: Path) -> list[tuple[int, str]]:
    """Return (line, absolute module name) of every import of ``path``."""
    package = path.relative_to(PACKAGE.parent).parts[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = '.'.join(package[:len(package) - node.level + 1] if node.level else ())
            module = '.'.join(x for x in (base, node.module or '') if x)
            if module == 'haptic_settle':
                found += [(node.lineno, f'{module}.{alias.name}') for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def upward(path: Path) -> list[str]:
    """Return one line per import of ``path`` that does not point down the layers."""
    parts = path.relative_to(PACKAGE).parts
    if len(parts) == 1:
        return []
    layer = parts[0]
    wrong = []
    for line, module in imported(path):
        names = module.split('.')
        if names[0] != 'haptic_settle' or len(names) < 2 or names[1] == layer:
            continue
        target = names[1]
        if target not in RANK or RANK[target] <= RANK[layer]:
            wrong.append(f'{path.relative_to(PACKAGE.parent)}:{line} ({layer}) imports '
                         f'{module} ({target})')
    return wrong


def test_every_sub_package_has_a_layer():
    packages = {p.parent.name for p in PACKAGE.glob('*/__init__.py')}
    assert packages == set(RANK)


@pytest.mark.parametrize('path', MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path):
    assert not upward(path), '\n'.join(upward(path))


def test_an_upward_import_is_named(tmp_path, monkeypatch):
    # The check itself: an analysis module importing the experiment is named.
    fake = tmp_path / 'haptic_settle'
    (fake / 'analysis').mkdir(parents=True)
    module = fake / 'analysis' / 'bad.py'
    module.write_text('def f():\n    from haptic_settle.experiment import runner\n'
                      'from .. import nodes\nfrom . import trials\n')
    monkeypatch.setattr(f'{__name__}.PACKAGE', fake)
    assert upward(module) == [
        'haptic_settle/analysis/bad.py:3 (analysis) imports haptic_settle.nodes (nodes)',
        'haptic_settle/analysis/bad.py:2 (analysis) imports haptic_settle.experiment '
        '(experiment)']
