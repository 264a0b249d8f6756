"""rosbag2 / MCAP bag I/O for rpe-ros, without ROS (no rclpy import).

    typestore    type names, the rosbags type store, RIHS01 type hashes, offered QoS
    writer       BagWriter: the mcap library's Writer + size split + flush by chunk age
    reader       lenient scan (mcap's stream reader), summaries, the files of a bag
    decode       vectorised numpy CDR decoder of Transitions messages
    load         load_transitions (-> TransitionBatch), priorities, iter_messages
    maintenance  bag_info / format_info (``bag info``), recover
    export       D4RL (.hdf5/.npz) and Minari datasets, actions in the env's units

Bag content is data, never code: nothing here unpickles or evaluates anything.
"""
from .errors import BagError
from .dataset_export import ACTION_UNITS, export_d4rl, export_minari, split_episodes
from .load import LoadReport, bag_topics, iter_messages, load_transitions, restore_priorities
from .maintenance import (bag_info, format_info, iter_deliveries, recover,
                          transition_duplicates)
from .reader import McapScan, bag_files, iter_scans, read_metadata, read_summary, scan_mcap
from .typestore import (BAG_VERSION, MCAP_MAGIC, PRIORITY_UPDATE, REPLAY_STATS,
                        RMW_DURATION_INFINITE, ROS_DISTRO, TRANSITIONS, bag_typestore, current_cdr,
                        dump_qos, find_msg_dir,
                        message_definition, qos_from_dict, qos_list, qos_profiles,
                        schema_matches, type_hash, typestore)
from .writer import BagWriter, Topic

__all__ = [
    'ACTION_UNITS', 'BAG_VERSION', 'BagError', 'BagWriter', 'LoadReport', 'MCAP_MAGIC',
    'McapScan', 'PRIORITY_UPDATE', 'REPLAY_STATS', 'RMW_DURATION_INFINITE', 'ROS_DISTRO',
    'TRANSITIONS', 'Topic',
    'bag_files', 'bag_info', 'bag_topics', 'dump_qos', 'export_d4rl', 'export_minari',
    'find_msg_dir', 'format_info', 'iter_deliveries', 'iter_messages', 'iter_scans',
    'load_transitions',
    'message_definition', 'qos_from_dict', 'qos_list', 'qos_profiles', 'read_metadata',
    'read_summary', 'recover', 'restore_priorities', 'scan_mcap', 'split_episodes',
    'transition_duplicates', 'type_hash', 'typestore', 'bag_typestore', 'current_cdr',
    'schema_matches',
]
