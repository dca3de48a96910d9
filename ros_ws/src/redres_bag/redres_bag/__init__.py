"""redres bags: rosbag2 layout with MCAP storage, written and read without rclpy.

Layout (docs/design.md, "Bags")::

    <bag>/metadata.yaml          rosbag2_bagfile_information, version 9
    <bag>/<bag name>_0.mcap      profile "ros2", schemas "ros2msg", messages CDR

One job per module: :mod:`~redres_bag.errors` (the BagError family),
:mod:`~redres_bag.paths` (the bag-path resolver of every command),
:mod:`~redres_bag.metadata` (metadata.yaml, QoS, custom_data), :mod:`~redres_bag.cdr`
(typestore and CDR decoding), :mod:`~redres_bag.messages` (message builders),
:mod:`~redres_bag.writer`, :mod:`~redres_bag.reader` (the fast reader and the raw
messages), :mod:`~redres_bag.checks` (is a bag complete), :mod:`~redres_bag.repair`, and
:mod:`~redres_bag.headless` (the bag of a headless run; imported on its own, it needs the
simulator). The public names are re-exported here: ``from redres_bag import read_bag``.
"""

from redres_bag.cdr import decode_cdr, typestore
from redres_bag.checks import McapStats, check_complete, check_mcap, is_complete, mcap_stats
from redres_bag.errors import BagError, BagExistsError, BagFormatError, BagWriteError
from redres_bag.messages import (
                                 ParameterValueT,
                                 clock,
                                 diagnostic_array,
                                 joint_state,
                                 parameter_event,
                                 reference,
)
from redres_bag.metadata import (
                                 MCAP_MAGIC,
                                 REDRES_QOS_PROFILES,
                                 find_mcap,
                                 load_metadata,
                                 qos_profiles_yaml,
)
from redres_bag.paths import (
                                 DEFAULT_BAG_ROOT,
                                 bag_dir,
                                 check_bag_target,
                                 default_bag_path,
                                 resolve_bag_dir,
)
from redres_bag.reader import (
                                 BagData,
                                 BagMessages,
                                 ControllerStateSeries,
                                 DiagnosticRecord,
                                 JointStateSeries,
                                 RecordedParameterValue,
                                 ReferenceSeries,
                                 read_bag,
                                 read_messages,
)
from redres_bag.repair import RepairReport, repair_bag
from redres_bag.writer import BagWriter

__all__ = [
    "DEFAULT_BAG_ROOT",
    "MCAP_MAGIC",
    "REDRES_QOS_PROFILES",
    "BagData",
    "BagError",
    "BagExistsError",
    "BagFormatError",
    "BagMessages",
    "BagWriteError",
    "BagWriter",
    "ControllerStateSeries",
    "DiagnosticRecord",
    "JointStateSeries",
    "McapStats",
    "ParameterValueT",
    "RecordedParameterValue",
    "ReferenceSeries",
    "RepairReport",
    "bag_dir",
    "check_bag_target",
    "check_complete",
    "check_mcap",
    "clock",
    "decode_cdr",
    "default_bag_path",
    "diagnostic_array",
    "find_mcap",
    "is_complete",
    "joint_state",
    "load_metadata",
    "mcap_stats",
    "parameter_event",
    "qos_profiles_yaml",
    "read_bag",
    "read_messages",
    "reference",
    "repair_bag",
    "resolve_bag_dir",
    "typestore",
]
