# Parameters of the rpe-ros training graph (used by launch/train.launch.py).
# Defaults follow the paper; see README "Configuration" for the source of each value.
replay:
  ros__parameters:
    env_id: Hopper-v5
    strategy: rpe              # uniform | per | lap | la3p | maper | rpe
    strategy_options: '{}'     # YAML mapping for make_strategy, e.g. '{alpha: 0.7}'
    capacity: 1000000
    seed: 0
    min_size_to_sample: 10000  # = the random warm-up
    samples_per_insert: 1.0    # one gradient update per environment step
    error_buffer: 10.0
    stats_period: 1.0
sim:
  ros__parameters:
    env_id: Hopper-v5
    seed: 0
    exploration_noise: 0.1
    start_steps: 10000
    transitions_per_message: 1
    eval_every: 10000
    eval_episodes: 10
    max_steps: 1000000
learner:
  ros__parameters:
    config_file: ''            # a TrainConfig YAML (rpe-train's config.yaml works)
    algo: td3
    strategy: rpe
    env_id: Hopper-v5
    seed: 0
    requests_in_flight: 4
    policy_period: 10
    checkpoint_dir: ''
    checkpoint_every: 5000
    resume: false
recorder:
  ros__parameters:
    output: ''                 # '' = bags/<timestamp>
