"""Style as ROS CI checks it: ``ament_flake8`` (flake8 with the ament configuration).

The same check as the ``test_flake8.py`` of ``ros2 pkg create --build-type ament_python``:
pycodestyle with the ROS line length of 99, pyflakes, pep257 docstrings, the google import
order, single quotes, builtins, comprehensions.  ruff (``test_style.py``) misses some of
these (E302, E128, W391, the import order).
"""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

ROOT = Path(__file__).resolve().parent.parent
CHECKED = ('haptic_settle', 'test', 'bench', 'launch', 'setup.py')


@pytest.mark.slow
def test_ament_flake8(monkeypatch):
    monkeypatch.chdir(ROOT)
    rc, errors = main_with_errors(argv=[name for name in CHECKED if (ROOT / name).exists()])
    assert rc == 0, f'ament_flake8 found {len(errors)} problems:\n' + '\n'.join(errors)
