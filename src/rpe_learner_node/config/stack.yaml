# Parameters of the rpe-ros training graph (used by launch/train.launch.py).
# Only what differs from the nodes' own defaults is set here: those defaults are the
# config's (rpe_core.config TrainConfig / AgentConfig, i.e. the paper's), and the names
# are rpe-train's flags and config keys (rpe_graph.params; README "Node parameters").
# Add any parameter of that table to override it, e.g. `buffer_size: 200000` under replay.
replay:
  ros__parameters:
    env: Hopper-v5             # '' would accept any env
    replay: '{}'               # YAML mapping of strategy options, e.g. '{alpha: 0.7}'
sim:
  ros__parameters:
    env: Hopper-v5
learner:
  ros__parameters:
    config: ''                 # a TrainConfig YAML (rpe-train's config.yaml works)
    out: ''                    # run directory for checkpoints/step_<N>/ ('' = none)
recorder:
  ros__parameters:
    output: ''                 # '' = bags/<timestamp>
