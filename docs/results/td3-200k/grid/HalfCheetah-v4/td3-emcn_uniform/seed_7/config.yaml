algo: td3
buffer: emcn_uniform
preset: paper
env: HalfCheetah-v4
env_kwargs: {}
gym_packages: []
wrappers: []
steps: 200000
seed: 7
start_steps: 10000
eval_every: 10000
eval_episodes: 10
buffer_size: 1000000
updates_per_step: 1
checkpoint_every: 10000
replay: {}
agent:
  batch_size: 256
  actor_lr: 0.0003
  critic_lr: 0.0003
  hidden:
  - 256
  - 256
  gamma: 0.99
  tau: 0.005
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
  exploration_noise: 0.1
  autotune_alpha: true
  target_entropy: null
  alpha_init: 0.01
  alpha_lr: 0.001
  log_std_min: -20.0
  log_std_max: 2.0
  xi_mode: calibrate
  xi:
  - 1.0
  - 1.0
  - 1.0
  device: cpu
  precision: fp32
meta:
  rpe_core_version: 0.1.0
  torch_version: 2.13.0+cpu
  numpy_version: 2.4.6
  env_spec:
    env_id: HalfCheetah-v4
    obs_dim: 17
    act_dim: 6
    action_low:
    - -1.0
    - -1.0
    - -1.0
    - -1.0
    - -1.0
    - -1.0
    action_high:
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    max_episode_steps: 1000
    single_instance: false
  device: cpu
  torch_threads: 1
  eval_seed: 107
  log_every: 1000
  strategy_class: EMCNUniformStrategy
  strategy_options: {}
  learning_starts: after storing transition t >= start_steps with buffer.size >= agent.batch_size
  seed_batch:
  - 6
  - 7
  provenance:
    commit: 000a7f15271018c8ce0730042562a6ea5aa8b440
    dirty: false
    rpe_core_version: 0.1.0
    cpu:
      model: AMD EPYC
      machine: x86_64
      logical_cpus: 2
      isa:
      - sse4_2
      - avx
      - avx2
      - fma
      - f16c
      - avx512f
      - avx512dq
      - avx512bw
      - avx512vl
      - avx512_vnni
      - avx512_bf16
      - avx_vnni
    python: 3.11.7
    torch: 2.13.0+cpu
    numpy: 2.4.6
    mujoco: 4.0.1
    threads: 1
    seeds_together:
    - 6
    - 7
sources:
  agent.batch_size:
    value: 256
    source: '[paper] mini-batch of 256'
  agent.actor_lr:
    value: 0.0003
    source: '[paper] Adam, actor lr 3e-4'
  agent.critic_lr:
    value: 0.0003
    source: '[paper] Adam, critic lr 3e-4'
  agent.hidden:
    value:
    - 256
    - 256
    source: '[paper] two hidden layers of 256'
  agent.gamma:
    value: 0.99
    source: '[paper][TD3] discount 0.99'
  agent.tau:
    value: 0.005
    source: '[paper][TD3] Polyak rate 0.005'
  agent.policy_noise:
    value: 0.2
    source: '[paper][TD3] target policy smoothing std 0.2'
  agent.noise_clip:
    value: 0.5
    source: '[paper][TD3] smoothing noise clipped to +-0.5'
  agent.policy_delay:
    value: 2
    source: '[paper][TD3] actor and targets every 2 critic updates'
  agent.exploration_noise:
    value: 0.1
    source: '[paper][TD3] N(0, 0.1) exploration'
  agent.autotune_alpha:
    value: true
    source: '[paper][SAC] automatic entropy tuning'
  agent.target_entropy:
    value: null
    source: '[paper][SAC] null = -|A|'
  agent.alpha_init:
    value: 0.01
    source: '[ref] init_temperature 0.01 (rpe_per_sac.py; the paper is silent)'
  agent.alpha_lr:
    value: 0.001
    source: '[ref] log_alpha Adam lr 1e-3 (rpe_per_sac.py; the paper is silent)'
  agent.log_std_min:
    value: -20.0
    source: '[paper][SAC] log-std clamped to [-20, 2]'
  agent.log_std_max:
    value: 2.0
    source: '[paper][SAC] log-std clamped to [-20, 2]'
  agent.xi_mode:
    value: calibrate
    source: '[ref] xi2, xi3 calibrated once after the first update to mean(TD^2)/mean(error),
      then fixed (rpe_per_td3.py; the paper gives no values)'
  agent.xi:
    value:
    - 1.0
    - 1.0
    - 1.0
    source: '[ref] initial scales 1.0 (the paper gives no values)'
  agent.device:
    value: cpu
    source: '[choice] cpu'
  agent.precision:
    value: fp32
    source: '[choice]'
  env:
    value: HalfCheetah-v4
    source: '[set] in this configuration'
  steps:
    value: 200000
    source: '[set] in this configuration'
  start_steps:
    value: 10000
    source: '[choice] 10,000 random warm-up steps for every method (ref 1,000, TD3
      25,000)'
  eval_every:
    value: 10000
    source: '[paper] every 10,000 steps'
  eval_episodes:
    value: 10
    source: '[paper] 10 deterministic episodes'
  buffer_size:
    value: 1000000
    source: '[paper][TD3] 1M transitions'
  updates_per_step:
    value: 1
    source: '[paper] one gradient update per environment step'
