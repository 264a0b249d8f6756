cmake_minimum_required(VERSION 3.8)
project(rpe_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Transitions.msg"
  "msg/PriorityUpdate.msg"
  "msg/PolicyParameters.msg"
  "msg/TrainingStats.msg"
  "msg/ReplayStats.msg"
  "msg/EvaluationResult.msg"
  "msg/EpisodeStats.msg"
  "msg/SimStats.msg"
  "msg/FlowControl.msg"
  "srv/SampleBatch.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
