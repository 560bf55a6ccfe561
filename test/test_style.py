"""Style as a test, the ROS way: ``ruff check`` (pycodestyle, pyflakes, pep257, ...)."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent
CHECKED = ('haptic_settle', 'test', 'bench', 'launch', 'setup.py')


def test_ruff_check():
    paths = [name for name in CHECKED if (ROOT / name).exists()]
    result = subprocess.run(
        [str(Path(sys.executable).parent / 'ruff'), 'check', '--no-cache',
         '--config', str(ROOT / 'ruff.toml'), '--output-format', 'concise', *paths],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    print(result.stdout, result.stderr)
    assert result.returncode == 0, f'ruff check found problems:\n{result.stdout}{result.stderr}'
