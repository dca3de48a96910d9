"""The redres graph for a full ROS 2 install: ``ros2 launch redres_cli redres.launch.py``.

    ros2 launch redres_cli redres.launch.py scenario:=/path/to/circular.yaml bag:=bags/run1

Starts the three nodes with the scenario's params file, the recorder (records the launch's
own nodes), and shuts the launch down when the plant finishes. The nodes are lifecycle
nodes; here they configure and activate themselves (``autostart: true``, as nav2's
lifecycle manager would drive them), and the plant starts its run once the controller is
connected (the recorder's transient-local readers get the first messages from the writers'
history whenever they match). ``redres launch`` does the
same without the launch wheel (and checks the recorded counts and the run's verdict).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("redres_cli")
    scenario = LaunchConfiguration("scenario")
    bag = LaunchConfiguration("bag")
    nodes = [Node(package=pkg, executable=pkg, name=pkg, output="screen",
                  parameters=[scenario, {"autostart": True}])
             for pkg in ("redres_traj", "redres_controller", "redres_sim")]
    recorder = ExecuteProcess(cmd=["redres_recorder", "--out", bag], output="screen")
    plant = nodes[-1]
    return LaunchDescription([
        DeclareLaunchArgument("scenario",
                              default_value=os.path.join(share, "config", "linear.yaml"),
                              description="scenario params file"),
        DeclareLaunchArgument("bag", default_value="bags/launch",
                              description="bag folder to create"),
        recorder,
        *nodes,
        RegisterEventHandler(OnProcessExit(target_action=plant,
                                           on_exit=[EmitEvent(event=Shutdown())])),
    ])
