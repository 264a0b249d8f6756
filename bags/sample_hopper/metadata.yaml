rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    recorder: rpe_replay_node/recorder
  duration:
    nanoseconds: 3144815904
  files:
  - duration:
      nanoseconds: 3144815904
    message_count: 777
    path: sample_hopper_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797295039364452599
  message_count: 777
  relative_file_paths:
  - sample_hopper_0.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 1797295039364452599
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 4
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 177
    topic_metadata:
      name: /episodes
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/EpisodeStats
      type_description_hash: 
        RIHS01_e0db7c19c6df22ab521af3cb32355afae456f288809593f57d3dfeffb18ebf88
  - message_count: 0
    topic_metadata:
      name: /evaluation
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 1\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/EvaluationResult
      type_description_hash: 
        RIHS01_7b8e6c6eba7a1f6407d0d084cdbef22b23efab2b5c7dbdea3a80197834d1f070
  - message_count: 6
    topic_metadata:
      name: /replay/flow
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 1\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/FlowControl
      type_description_hash: 
        RIHS01_9ea86a002550199204803b65b2ba75f4b30d95930cc35f44f7d604b3b57b9cfd
  - message_count: 4
    topic_metadata:
      name: /replay/stats
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/ReplayStats
      type_description_hash: 
        RIHS01_b3aec4921727c8864e56afe732a97a8bb65b3deebce09461ca8ce1baf630c98b
  - message_count: 4
    topic_metadata:
      name: /sim/stats
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/SimStats
      type_description_hash: 
        RIHS01_59cf5876e29513ed6e1f39c4a9fa42bdcc00af598421f441ae3ef49e2d9d4521
  - message_count: 582
    topic_metadata:
      name: /transitions
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: rpe_interfaces/msg/Transitions
      type_description_hash: 
        RIHS01_3045569d11736208de1cd90f4323536319c37101a69e99e369ec67e71782ba5f
  version: 8
