"""The 1 kHz loop nodes start without the analysis stack.

Every node process imports its module at start: rosbags, scipy and matplotlib would cost
about 0.1 to 0.3 s of CPU each time (docs/benchmarks.md, Test suite), and the wall, the
delay node, the driver and the controller use none of them (their CDR reads are
:mod:`haptic_settle.bag.cdr`, numpy only).
"""

import json
import subprocess
import sys

LOOP_MODULES = ('haptic_settle.nodes.virtual_wall', 'haptic_settle.nodes.delay_injection',
                'haptic_settle.nodes.joint_driver', 'haptic_settle.nodes.controller')
HEAVY = ('rosbags', 'scipy', 'matplotlib')


def loaded_packages(modules, packages):
    """Return which of ``packages`` a fresh interpreter has loaded after importing ``modules``."""
    code = ('import json, sys\n' + ''.join(f'import {name}\n' for name in modules)
            + f'print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & '
            f'{set(packages)!r})))')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60, check=True)
    return json.loads(done.stdout)


def test_the_loop_nodes_import_neither_rosbags_nor_scipy_nor_matplotlib():
    assert loaded_packages(LOOP_MODULES, HEAVY) == []


def test_the_check_sees_a_heavy_import():
    # The experiment node records the bag: it imports rosbags.
    assert loaded_packages(['haptic_settle.nodes.experiment'], HEAVY) != []
