"""The package metadata colcon and ``ros2 run`` rely on: package.xml, setup.py, setup.cfg."""

import configparser
import importlib
import os
from pathlib import Path
import re

from catkin_pkg.package import parse_package
import pytest
from ros_harness import NODE_EXECUTABLES as NODES
from setuptools._distutils.core import run_setup

ROOT = Path(__file__).resolve().parent.parent
REQUIRED_EXEC_DEPENDS = {'rclpy', 'sensor_msgs', 'std_msgs', 'rcl_interfaces',
                         'python3-numpy', 'python3-scipy', 'rosbags'}
EMAIL = re.compile(r'^[A-Za-z0-9._%+-]+@[A-Za-z0-9-]+(\.[A-Za-z0-9-]+)*\.[A-Za-z]{2,}$')


@pytest.fixture(scope='module')
def package():
    return parse_package(str(ROOT / 'package.xml'))


@pytest.fixture(scope='module')
def distribution():
    cwd = os.getcwd()
    os.chdir(ROOT)  # setup.py globs config/ and launch/ relative to the working directory
    try:
        return run_setup('setup.py', stop_after='init')
    finally:
        os.chdir(cwd)


def console_scripts(distribution):
    return dict(tuple(part.strip() for part in entry.split('='))
                for entry in distribution.entry_points['console_scripts'])


def test_package_xml_is_valid_format_3_ament_python(package):
    package.validate()  # raises InvalidPackage (what makes colcon fall back to plain Python)
    assert package.name == 'haptic_settle'
    assert package.package_format == 3
    assert package.get_build_type() == 'ament_python'


def test_package_xml_dependencies(package):
    exec_depends = {dependency.name for dependency in package.exec_depends}
    assert REQUIRED_EXEC_DEPENDS <= exec_depends, REQUIRED_EXEC_DEPENDS - exec_depends
    assert 'python3-pytest' in {dependency.name for dependency in package.test_depends}


def test_maintainer_email_is_real(package):
    assert package.maintainers
    for maintainer in package.maintainers:
        assert EMAIL.match(maintainer.email), maintainer.email
        assert maintainer.email.split('@')[1] not in ('example.com', 'example.org', 'localhost')


def test_setup_py_matches_package_xml(package, distribution):
    assert distribution.get_name() == package.name
    assert distribution.get_version() == package.version
    assert distribution.get_license() == package.licenses[0]


def test_console_scripts_are_the_five_nodes_and_the_cli(distribution):
    scripts = console_scripts(distribution)
    assert scripts == {**{node: f'haptic_settle.nodes.{node}:main' for node in NODES},
                       'haptic-settle': 'haptic_settle.cli.main:main'}


@pytest.mark.parametrize('node', NODES + ('haptic-settle',))
def test_console_script_target_is_importable(distribution, node):
    module, function = console_scripts(distribution)[node].split(':')
    assert callable(getattr(importlib.import_module(module), function))


def test_scripts_are_installed_where_ros2_run_looks():
    config = configparser.ConfigParser()
    config.read(ROOT / 'setup.cfg')
    assert config['develop']['script_dir'] == '$base/lib/haptic_settle'
    assert config['install']['install_scripts'] == '$base/lib/haptic_settle'


def test_every_python_package_is_packaged(distribution):
    source_dirs = {str(path.parent.relative_to(ROOT)).replace(os.sep, '.')
                   for path in (ROOT / 'haptic_settle').rglob('*.py')
                   if '__pycache__' not in path.parts}
    assert source_dirs <= set(distribution.packages), 'missing __init__.py in a package?'


def test_marker_package_xml_config_and_launch_are_installed(distribution):
    installed = {(directory, source) for directory, sources in distribution.data_files
                 for source in sources}
    assert ('share/ament_index/resource_index/packages', 'resource/haptic_settle') in installed
    assert (ROOT / 'resource' / 'haptic_settle').is_file()
    assert ('share/haptic_settle', 'package.xml') in installed
    for folder in ('config', 'launch'):
        files = {(f'share/haptic_settle/{folder}', f'{folder}/{path.name}')
                 for path in (ROOT / folder).iterdir()
                 if path.is_file() and not path.name.startswith('.')}
        assert files, f'{folder}/ has no files'
        assert files <= installed, files - installed


def _pins(path):
    pins = {}
    for line in (ROOT / path).read_text().splitlines():
        line = line.split('#')[0].strip()
        if line:
            name, _, version = line.partition('==')
            pins[re.sub(r'[-_.]+', '-', name.split('[')[0]).lower()] = version
    return pins


def test_lock_pins_every_direct_requirement_at_its_version():
    direct, locked = _pins('requirements.txt'), _pins('requirements.lock')
    assert all(locked) and all(direct.values()), 'every line of both files is name==version'
    assert {name: locked.get(name) for name in direct} == direct


def test_license_is_the_apache_license_package_xml_declares(package):
    assert [str(license_) for license_ in package.licenses] == ['Apache-2.0']
    text = (ROOT / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
