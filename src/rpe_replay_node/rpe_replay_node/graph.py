"""Names and QoS of the rpe-ros graph, shared by all nodes.

Topic names are relative, so a whole stack can live in a namespace
(``--ros-args -r __ns:=/robot1``); ``/diagnostics`` is absolute, as ROS tools expect.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

TRANSITIONS = 'transitions'            # rpe_interfaces/msg/Transitions      sim -> replay
POLICY = 'policy'                      # rpe_interfaces/msg/PolicyParameters learner -> sim
PRIORITY_UPDATES = 'priority_updates'  # rpe_interfaces/msg/PriorityUpdate   learner -> replay
SAMPLE_BATCH = 'sample_batch'          # rpe_interfaces/srv/SampleBatch      replay service
FLOW = 'replay/flow'                   # rpe_interfaces/msg/FlowControl      replay -> sims, learner
REPLAY_STATS = 'replay/stats'          # rpe_interfaces/msg/ReplayStats
LEARNER_STATS = 'learner/stats'        # rpe_interfaces/msg/TrainingStats
SIM_STATS = 'sim/stats'                # rpe_interfaces/msg/SimStats
EPISODES = 'episodes'                  # rpe_interfaces/msg/EpisodeStats
EVALUATION = 'evaluation'              # rpe_interfaces/msg/EvaluationResult
DIAGNOSTICS = '/diagnostics'           # diagnostic_msgs/msg/DiagnosticArray

# Experience must not be dropped: reliable, deep queue.
TRANSITIONS_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE,
                             history=HistoryPolicy.KEEP_LAST)
PRIORITY_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# Latest value matters, and a late-joining sim must get it at once: latched.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# Evaluations are rare and must reach the run-directory writer even if it joins late.
EVALUATION_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
