"""Launch the haptic loop: joint_driver, delay_injection and virtual_wall.

For ROS 2 installations with ``launch``/``launch_ros``; without them use
``haptic-settle bringup --config ...`` (haptic_settle.cli.bringup).  Arguments:

- ``config``: parameters YAML with a ``ros__parameters`` section per node
  (default: the package's ``config/mock.yaml``; ``config/lwr_joint5.yaml`` for the LWR).
- ``namespace``: namespace of all three nodes (default: none).  The packaged configs key
  each node ``/**/<node>``, so they apply in any namespace; a file of your own with bare
  ``virtual_wall:`` keys applies only without one (each node then warns that the file set
  none of its parameters).  Two loops side by side::

      ros2 launch haptic_settle haptic_loop.launch.py namespace:=left
      ros2 launch haptic_settle haptic_loop.launch.py namespace:=right

    ros2 launch haptic_settle haptic_loop.launch.py config:=/path/to/lwr_joint5.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

LOOP_NODES = ('joint_driver', 'delay_injection', 'virtual_wall')


def generate_launch_description():
    """Return the loop's launch description."""
    default_config = os.path.join(get_package_share_directory('haptic_settle'), 'config',
                                  'mock.yaml')
    config = LaunchConfiguration('config')
    namespace = LaunchConfiguration('namespace')
    nodes = [Node(package='haptic_settle', executable=name, name=name, namespace=namespace,
                  parameters=[config], output='screen', emulate_tty=True)
             for name in LOOP_NODES]
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=default_config,
                              description='parameters YAML (ros__parameters per node)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the loop nodes'),
        *nodes,
    ])
