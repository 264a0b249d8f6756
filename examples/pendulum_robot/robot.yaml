# The example pendulum robot (pendulum_robot.py) as an environment:
#   rpe-train --env ros:examples/pendulum_robot/robot.yaml ...
observation:
  - topic: /joint_states
    type: sensor_msgs/msg/JointState
    joints: [slider, hinge]
    fields: [position, velocity]
action:
  topic: /effort_controller/commands
  type: std_msgs/msg/Float64MultiArray
  low: [-3.0]
  high: [3.0]
reward:
  function: pendulum_task:reward      # pendulum_task.py, next to this file
reset:
  service: /reset_simulation
  type: std_srvs/srv/Empty
max_episode_steps: 1000               # InvertedPendulum-v5's limit
mode: lockstep                        # the robot's mode:=lockstep; period for mode:=realtime
match: stamp
control_period: 0.04                  # frame_skip 2 x timestep 0.02
timeout: 2.0
max_age: 0.2
